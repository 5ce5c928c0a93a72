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
use talus_engine::{Comm, CommRef};

/// The world communicator of an initialised MPI.
pub struct MpiComm {
    world: Mutex<SimpleCommunicator>,
    rank: usize,
    size: usize,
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
        world: Mutex::new(world),
        rank,
        size,
    });
    Some((universe, comm))
}

fn displacements(counts: &[Count]) -> Vec<Count> {
    counts
        .iter()
        .scan(0, |acc, &c| {
            let d = *acc;
            *acc += c;
            Some(d)
        })
        .collect()
}

impl Comm for MpiComm {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.size
    }

    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        let w = self.world.lock().unwrap();
        let mut counts = vec![0 as Count; self.size];
        w.all_gather_into(&(mine.len() as Count), &mut counts[..]);
        let displs = displacements(&counts);
        let total: Count = counts.iter().sum();
        // empty buffers get storage of their own: two empty Vecs share one dangling
        // address, which MPI takes for aliased send and receive buffers
        let mut buf = vec![0u8; total as usize + 1];
        let spare = [0u8; 1];
        let send = if mine.is_empty() { &spare[..0] } else { mine };
        {
            let mut part = PartitionMut::new(&mut buf[..total as usize], &counts[..], &displs[..]);
            w.all_gather_varcount_into(send, &mut part);
        }
        (0..self.size)
            .map(|r| buf[displs[r] as usize..(displs[r] + counts[r]) as usize].to_vec())
            .collect()
    }

    fn all_to_all(&self, out: &[Vec<u8>]) -> Vec<Vec<u8>> {
        let w = self.world.lock().unwrap();
        let send_counts: Vec<Count> = out.iter().map(|b| b.len() as Count).collect();
        let mut recv_counts = vec![0 as Count; self.size];
        w.all_to_all_into(&send_counts[..], &mut recv_counts[..]);
        // (one spare byte each: see all_gather)
        let mut send: Vec<u8> = out.concat();
        let ns = send.len();
        send.push(0);
        let sd = displacements(&send_counts);
        let rd = displacements(&recv_counts);
        let nr = recv_counts.iter().sum::<Count>() as usize;
        let mut recv = vec![0u8; nr + 1];
        {
            let sp = Partition::new(&send[..ns], &send_counts[..], &sd[..]);
            let mut rp = PartitionMut::new(&mut recv[..nr], &recv_counts[..], &rd[..]);
            w.all_to_all_varcount_into(&sp, &mut rp);
        }
        (0..self.size)
            .map(|r| recv[rd[r] as usize..(rd[r] + recv_counts[r]) as usize].to_vec())
            .collect()
    }

    fn exchange_f64(&self, sends: &[(usize, &[f64])], recvs: &mut [(usize, &mut [f64])]) {
        let w = self.world.lock().unwrap();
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
        let w = self.world.lock().unwrap();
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
        let w = self.world.lock().unwrap();
        w.all_gather_into(mine, out);
    }

    fn any(&self, v: bool) -> bool {
        let w = self.world.lock().unwrap();
        let mut out = 0u8;
        w.all_reduce_into(&(v as u8), &mut out, SystemOperation::max());
        out != 0
    }

    fn sum_u64s(&self, v: &mut [u64]) {
        let w = self.world.lock().unwrap();
        let mine = v.to_vec();
        w.all_reduce_into(&mine[..], v, SystemOperation::sum());
    }

    fn barrier(&self) {
        self.world.lock().unwrap().barrier();
    }
}
