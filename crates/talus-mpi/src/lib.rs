//! # talus-mpi
//!
//! The engine's [`Comm`] over MPI (rsmpi, on the system's OpenMPI or MPICH), so that
//! `mpirun -np N talus run ...` runs one simulation on N processes. Built only with the
//! `mpi` feature of the `talus` crate; the default build needs no system library.
//!
//! MPI is initialised with `MPI_THREAD_SERIALIZED`: the engine calls it from whichever
//! thread runs the time loop, one call at a time (the calls go through a mutex).

#![warn(missing_docs)]

use mpi::collective::SystemOperation;
use mpi::datatype::{Partition, PartitionMut};
use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::Count;
use std::sync::{Arc, Mutex};
use talus_engine::{Comm, CommRef, Received};

/// The world communicator of an initialised MPI.
pub struct MpiComm {
    world: Mutex<World>,
    rank: usize,
    size: usize,
}

/// The communicator and the scratch of its collectives (kept between calls: the
/// exchanges of a neighbour build allocate nothing once they have room).
struct World {
    comm: SimpleCommunicator,
    send_counts: Vec<Count>,
    recv_counts: Vec<Count>,
    send_displs: Vec<Count>,
    recv_displs: Vec<Count>,
    send: Vec<u8>,
    words: Vec<u64>,
}

// SAFETY: MPI is initialised with MPI_THREAD_SERIALIZED and every call goes through the
// mutex, so at most one thread is inside MPI at a time.
unsafe impl Send for MpiComm {}
unsafe impl Sync for MpiComm {}

/// Initialises MPI; keep the universe alive until the end of the program (MPI is finalised
/// when it drops).
pub fn init() -> Option<(Universe, CommRef)> {
    let (universe, _level) = mpi::initialize_with_threading(mpi::Threading::Serialized)?;
    let world = universe.world();
    let (rank, size) = (world.rank() as usize, world.size() as usize);
    let comm: CommRef = Arc::new(MpiComm {
        world: Mutex::new(World {
            comm: world,
            send_counts: Vec::new(),
            recv_counts: Vec::new(),
            send_displs: Vec::new(),
            recv_displs: Vec::new(),
            send: Vec::new(),
            words: Vec::new(),
        }),
        rank,
        size,
    });
    Some((universe, comm))
}

/// The offsets of consecutive blocks of `counts` into `out`.
fn displacements(counts: &[Count], out: &mut Vec<Count>) {
    out.clear();
    let mut acc = 0;
    for &c in counts {
        out.push(acc);
        acc += c;
    }
}

/// Makes `into` hold `total` received bytes (and a spare one, so that an empty buffer has
/// storage of its own: two empty Vecs share one dangling address, which MPI takes for
/// aliased send and receive buffers), with the ranks' bounds from `displs`.
fn make_room(into: &mut Received, displs: &[Count], total: usize) {
    into.bytes.clear();
    into.bytes.resize(total + 1, 0);
    into.bounds.clear();
    into.bounds.extend(displs.iter().map(|&d| d as usize));
    into.bounds.push(total);
}

/// `r`'s messages, one vector a rank.
fn split(r: &Received) -> Vec<Vec<u8>> {
    (0..r.ranks()).map(|k| r.from(k).to_vec()).collect()
}

impl Comm for MpiComm {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.size
    }

    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        let mut r = Received::default();
        self.all_gather_into(mine, &mut r);
        split(&r)
    }

    fn all_gather_into(&self, mine: &[u8], into: &mut Received) {
        let mut guard = self.world.lock().unwrap();
        let s = &mut *guard;
        s.recv_counts.clear();
        s.recv_counts.resize(self.size, 0);
        s.comm
            .all_gather_into(&(mine.len() as Count), &mut s.recv_counts[..]);
        displacements(&s.recv_counts, &mut s.recv_displs);
        let total = s.recv_counts.iter().sum::<Count>() as usize;
        make_room(into, &s.recv_displs, total);
        // (a send buffer of its own storage too: see make_room)
        let spare = [0u8; 1];
        let send = if mine.is_empty() { &spare[..0] } else { mine };
        {
            let mut part = PartitionMut::new(
                &mut into.bytes[..total],
                &s.recv_counts[..],
                &s.recv_displs[..],
            );
            s.comm.all_gather_varcount_into(send, &mut part);
        }
        into.bytes.truncate(total);
    }

    fn all_to_all(&self, out: &[Vec<u8>]) -> Vec<Vec<u8>> {
        let mut r = Received::default();
        self.all_to_all_into(out, &mut r);
        split(&r)
    }

    fn all_to_all_into(&self, out: &[Vec<u8>], into: &mut Received) {
        let mut guard = self.world.lock().unwrap();
        let s = &mut *guard;
        s.send_counts.clear();
        s.send_counts.extend(out.iter().map(|b| b.len() as Count));
        s.recv_counts.clear();
        s.recv_counts.resize(self.size, 0);
        s.comm
            .all_to_all_into(&s.send_counts[..], &mut s.recv_counts[..]);
        // (one spare byte each: see make_room)
        s.send.clear();
        for b in out {
            s.send.extend_from_slice(b);
        }
        let ns = s.send.len();
        s.send.push(0);
        displacements(&s.send_counts, &mut s.send_displs);
        displacements(&s.recv_counts, &mut s.recv_displs);
        let nr = s.recv_counts.iter().sum::<Count>() as usize;
        make_room(into, &s.recv_displs, nr);
        {
            let sp = Partition::new(&s.send[..ns], &s.send_counts[..], &s.send_displs[..]);
            let mut rp = PartitionMut::new(
                &mut into.bytes[..nr],
                &s.recv_counts[..],
                &s.recv_displs[..],
            );
            s.comm.all_to_all_varcount_into(&sp, &mut rp);
        }
        into.bytes.truncate(nr);
    }

    fn exchange_f64(&self, sends: &[(usize, &[f64])], recvs: &mut [(usize, &mut [f64])]) {
        let guard = self.world.lock().unwrap();
        let w = &guard.comm;
        // (the requests of the few peers of a step on the stack, any beyond them in a
        // vector: nothing allocated for a slab's two neighbours)
        const FEW: usize = 8;
        mpi::request::scope(|scope| {
            let mut few: [Option<_>; FEW] = std::array::from_fn(|_| None);
            let mut more = Vec::new();
            let mut n = 0;
            let mut keep = |r| {
                if n < FEW {
                    few[n] = Some(r);
                } else {
                    more.push(r);
                }
                n += 1;
            };
            for (peer, buf) in recvs.iter_mut() {
                keep(
                    w.process_at_rank(*peer as i32)
                        .immediate_receive_into(scope, &mut buf[..]),
                );
            }
            for (peer, data) in sends {
                keep(w.process_at_rank(*peer as i32).immediate_send(scope, *data));
            }
            for r in few.into_iter().flatten().chain(more) {
                r.wait();
            }
        });
    }

    fn max_f64s(&self, v: &mut [f64]) {
        let w = &self.world.lock().unwrap().comm;
        // (a copy on the stack for the few values of a step's reduction: no allocation)
        let mut few = [0.0f64; 8];
        if v.len() <= few.len() {
            few[..v.len()].copy_from_slice(v);
            w.all_reduce_into(&few[..v.len()], v, SystemOperation::max());
        } else {
            let mine = v.to_vec();
            w.all_reduce_into(&mine[..], v, SystemOperation::max());
        }
    }

    fn all_gather_fixed(&self, mine: &[u8], out: &mut [u8]) {
        assert_eq!(
            out.len(),
            mine.len() * self.size,
            "all_gather_fixed: buffer length"
        );
        if mine.is_empty() {
            return;
        }
        let w = &self.world.lock().unwrap().comm;
        w.all_gather_into(mine, out);
    }

    fn any(&self, v: bool) -> bool {
        let w = &self.world.lock().unwrap().comm;
        let mut out = 0u8;
        w.all_reduce_into(&(v as u8), &mut out, SystemOperation::max());
        out != 0
    }

    fn sum_u64s(&self, v: &mut [u64]) {
        let mut guard = self.world.lock().unwrap();
        let s = &mut *guard;
        // (a copy in the kept scratch: a balance's histogram allocates nothing)
        s.words.clear();
        s.words.extend_from_slice(v);
        s.comm
            .all_reduce_into(&s.words[..], v, SystemOperation::sum());
    }

    fn barrier(&self) {
        self.world.lock().unwrap().comm.barrier();
    }
}
