//! The relative rule's check skips the movers known to be apart from their candidates
//! (`talus_engine::skin_check`): on the benchmark's flowing heap the skip must change no
//! decision (the same builds and the same bits as testing every mover at every check)
//! while it does skip movers.

use talus::bench::{heap_bench_simulation, BENCH_SKIN};

#[test]
fn skipping_the_movers_known_apart_changes_no_build_and_no_bit() {
    let run = |every: bool| {
        let mut sim = heap_bench_simulation(1, BENCH_SKIN);
        sim.skin_check.test_every_mover = every;
        sim.run(400);
        let ck = &sim.skin_check;
        (
            sim.checksum(),
            sim.neighbor.builds,
            ck.checks,
            ck.kept,
            ck.tested,
            ck.apart,
        )
    };
    let skip = run(false);
    let all = run(true);
    assert_eq!(skip.0, all.0, "state checksum");
    assert_eq!(
        (skip.1, skip.2, skip.3),
        (all.1, all.2, all.3),
        "builds and checks"
    );
    assert!(skip.2 > 100 && skip.1 > 5, "the check ran: {skip:?}");
    assert_eq!(all.5, 0, "nothing skipped when every mover is tested");
    assert!(
        skip.5 > 0 && skip.4 < all.4,
        "the skip skipped: {skip:?} against {all:?}"
    );
}
