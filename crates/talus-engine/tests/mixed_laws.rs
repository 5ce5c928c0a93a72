//! A table of several laws (Hertz with history, Hooke with history with other constants
//! and `limit_damping`, Hooke without history) gives the same bits with the scalar, AVX2
//! and AVX-512 register kernels: groups of four pairs mixing laws take the vector path lane
//! by lane, groups with a law without history the scalar one. The level is chosen once per
//! process from the environment, so the test runs itself as a child under each switch.

use std::process::Command;
use talus_engine::{
    ContactModel, ContactParams, ContactTable, Domain, ParticleInit, SimConfig, Simulation, Wall,
    WallSide,
};

const NAME: &str = "mixed_laws_give_the_same_bits_at_every_vector_level";

/// 600 spheres of three types (two radii) thrown from a lattice onto a floor in a periodic
/// column; returns the state checksum after 1500 steps and the contacts summed over them.
fn run() -> (u64, usize) {
    let hertz = ContactParams::paper_cgs();
    let mut hooke_h = ContactParams::new(
        ContactModel::HookeHistory,
        2.0e5,
        None,
        3000.0,
        None,
        0.3,
        true,
    );
    hooke_h.limit_damping = true;
    let hooke = ContactParams::new(ContactModel::Hooke, 1.5e5, None, 2000.0, None, 0.4, false);
    let mut table = ContactTable::uniform(3, hertz);
    table.set(0, 1, hooke_h);
    table.set(1, 1, hooke_h);
    table.set(0, 2, hooke);
    table.set(1, 2, hertz);
    table.set(2, 2, hooke);
    let domain = Domain {
        lo: [0.0, 0.0, 0.0],
        hi: [1.2, 1.2, 4.0],
        periodic: [true, true, false],
        walls: vec![Wall {
            axis: 2,
            position: 0.0,
            side: WallSide::Above,
            params: hertz,
        }],
        outflow: vec![],
    };
    let mut cfg = SimConfig::new(domain, table, 1e-5, 0.01);
    cfg.gravity = [0.0, 0.0, -981.0];
    let mut rng = 2024u64;
    let mut next = || {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut parts = Vec::new();
    for k in 0..600u64 {
        let (i, j, l) = (k % 10, (k / 10) % 10, k / 100);
        let kind = (k % 3) as u32;
        let radius = if kind == 1 { 0.045 } else { 0.055 };
        parts.push(ParticleInit {
            id: k + 1,
            kind,
            radius,
            mass: ParticleInit::lammps_mass(radius, 2.5),
            x: [
                0.06 + 0.12 * i as f64 + 0.004 * next(),
                0.06 + 0.12 * j as f64 + 0.004 * next(),
                0.06 + 0.108 * l as f64 + 0.004 * next(),
            ],
            v: [
                100.0 * (next() - 0.5),
                100.0 * (next() - 0.5),
                -50.0 - 50.0 * next(),
            ],
            omega: [0.0; 3],
            frozen: false,
        });
    }
    let mut sim = Simulation::new(cfg, &parts);
    sim.setup();
    let _awake = talus_engine::KeepAwake::new();
    let mut contacts = 0;
    for _ in 0..1500 {
        sim.step();
        contacts += sim.stats.contacts;
    }
    assert!(sim.blow_up().is_none());
    (sim.checksum(), contacts)
}

#[test]
fn mixed_laws_give_the_same_bits_at_every_vector_level() {
    if std::env::var_os("TALUS_MIXED_LAWS_CHILD").is_some() {
        let (sum, contacts) = run();
        println!("mixed: {sum:016x} {contacts}");
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let child = |envs: &[(&str, &str)]| -> (String, usize) {
        let mut c = Command::new(&exe);
        c.args(["--exact", NAME, "--nocapture", "--test-threads", "1"]);
        c.env("TALUS_MIXED_LAWS_CHILD", "1");
        for (k, v) in envs {
            c.env(k, v);
        }
        let out = c.output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        assert!(
            out.status.success(),
            "{text}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // (the line may follow the harness's "test ... " on the same line)
        let at = text
            .find("mixed: ")
            .unwrap_or_else(|| panic!("no checksum in {text}"));
        let mut words = text[at + "mixed: ".len()..].split_whitespace();
        let sum = words.next().unwrap().to_string();
        (sum, words.next().unwrap().parse().unwrap())
    };
    let best = child(&[]);
    let avx2 = child(&[("TALUS_NO_AVX512", "1")]);
    let scalar = child(&[("TALUS_SCALAR", "1")]);
    // many contacts of every kind of pair were computed
    assert!(best.1 > 100_000, "only {} contacts", best.1);
    assert_eq!(best, avx2, "AVX-512 registers against AVX2");
    assert_eq!(best, scalar, "vector against scalar");
}
