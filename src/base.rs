//! The rough base: random sequential deposition of frozen spheres on the floor (each
//! sphere is placed at a random floor position, touching the floor, and kept if it
//! overlaps none placed before), until the target area fraction is covered. The flowing
//! heap benchmark's base (682 spheres on 10 cm^2) covers 0.536 of the floor; random
//! sequential deposition of equal disks jams at 0.547.

use crate::placement::Placement;
use crate::rng::Rng;
use crate::scenario::Loaded;
use crate::sizes::draw_diameter;
use talus_engine::ParticleInit;

/// The base particles of a scenario (ids from `first_id`), or none.
pub fn build_base(loaded: &Loaded, first_id: u64) -> Vec<ParticleInit> {
    let s = &loaded.scenario;
    let Some(b) = &s.base else {
        return Vec::new();
    };
    let d = &s.domain;
    let kind = loaded.material(&b.material);
    let density = s.materials[kind].density;
    let lo = b.lo.unwrap_or([d.lo[0], d.lo[1]]);
    let hi = b.hi.unwrap_or([d.hi[0], d.hi[1]]);
    let coverage = b.coverage.unwrap_or(0.5);
    let area = (hi[0] - lo[0]) * (hi[1] - lo[1]);
    let mut rng = Rng::new(b.seed.unwrap_or(1));
    let periodic_y = d.periodic.iter().any(|a| a.index() == 1)
        && !d.side_walls
        && lo[1] <= d.lo[1]
        && hi[1] >= d.hi[1];
    let mut placement = Placement::default();
    placement.reset(
        b.size.max_diameter(),
        [None, periodic_y.then(|| (d.lo[1], d.hi[1] - d.lo[1])), None],
    );
    let floor = d
        .walls
        .iter()
        .filter(|w| w.axis.index() == 2)
        .map(|w| w.position)
        .fold(d.lo[2], f64::max);
    let mut out = Vec::new();
    let mut covered = 0.0;
    let mut misses = 0u64;
    let mut next = draw_diameter(&b.size, &mut rng);
    while covered < coverage * area && misses < 100_000 {
        let r = 0.5 * next;
        let x = rng.range(lo[0] + r, hi[0] - r);
        let y = if periodic_y {
            rng.range(d.lo[1], d.hi[1])
        } else {
            rng.range(lo[1] + r, hi[1] - r)
        };
        let pos = [x, y, floor + r];
        if placement.fits(pos, r, 1e-9 * next) {
            placement.add(pos, r);
            out.push(ParticleInit {
                id: first_id + out.len() as u64,
                kind: kind as u32,
                radius: r,
                mass: ParticleInit::lammps_mass(r, density),
                x: pos,
                v: [0.0; 3],
                omega: [0.0; 3],
                frozen: true,
            });
            covered += std::f64::consts::PI * r * r;
            misses = 0;
            next = draw_diameter(&b.size, &mut rng);
        } else {
            misses += 1;
        }
    }
    out
}
