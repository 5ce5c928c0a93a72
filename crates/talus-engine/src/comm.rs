//! What the engine needs from a message-passing layer, so that one simulation can run on
//! several processes ("ranks") without the engine depending on MPI. [`Serial`] is the
//! one-process implementation; the `talus-mpi` crate implements [`Comm`] over MPI.
//!
//! Every collective is called by every rank in the same order.

use std::sync::Arc;

/// Collective and point-to-point operations between the ranks of one simulation.
pub trait Comm: Send + Sync {
    /// This rank (0-based).
    fn rank(&self) -> usize;
    /// Number of ranks.
    fn size(&self) -> usize;
    /// Every rank's bytes, in rank order.
    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>>;
    /// `out[r]` goes to rank `r`; returns what each rank sent to this one.
    fn all_to_all(&self, out: &[Vec<u8>]) -> Vec<Vec<u8>>;
    /// [`Comm::all_gather`] into a buffer of the caller's, kept between calls, so that the
    /// exchanges of a neighbour build allocate nothing once it has room.
    fn all_gather_into(&self, mine: &[u8], into: &mut Received) {
        into.set(&self.all_gather(mine));
    }
    /// [`Comm::all_to_all`] into a buffer of the caller's (see
    /// [`Comm::all_gather_into`]).
    fn all_to_all_into(&self, out: &[Vec<u8>], into: &mut Received) {
        into.set(&self.all_to_all(out));
    }
    /// Point to point: sends each `(peer, data)` and fills each `(peer, buffer)` with what
    /// that peer sent (the sizes are agreed beforehand).
    fn exchange_f64(&self, sends: &[(usize, &[f64])], recvs: &mut [(usize, &mut [f64])]);
    /// Every rank's `mine`, all of one length, in rank order in `out` (`out.len()` is
    /// that length times [`Comm::size`]): an all-gather into a buffer of the caller's, so
    /// that a step's exchange of its statistics allocates nothing.
    fn all_gather_fixed(&self, mine: &[u8], out: &mut [u8]) {
        let all = self.all_gather(mine);
        assert_eq!(
            out.len(),
            mine.len() * all.len(),
            "all_gather_fixed: buffer length"
        );
        for (o, b) in out.chunks_exact_mut(mine.len().max(1)).zip(&all) {
            o.copy_from_slice(b);
        }
    }
    /// The element-wise largest of `v` over all ranks, in place.
    fn max_f64s(&self, v: &mut [f64]) {
        let all = gather_words(self, v.iter().map(|x| x.to_bits()));
        for (k, x) in v.iter_mut().enumerate() {
            *x = all
                .iter()
                .map(|w| f64::from_bits(w[k]))
                .fold(f64::NEG_INFINITY, f64::max);
        }
    }
    /// `true` when `v` holds on any rank.
    fn any(&self, v: bool) -> bool {
        self.all_gather(&[v as u8]).iter().any(|b| b[0] != 0)
    }
    /// Element-wise sum of `v` over all ranks, in place.
    fn sum_u64s(&self, v: &mut [u64]) {
        let all = gather_words(self, v.iter().copied());
        for (k, x) in v.iter_mut().enumerate() {
            *x = all.iter().map(|w| w[k]).sum();
        }
    }
    /// Waits for every rank.
    fn barrier(&self) {
        let _ = self.all_gather(&[]);
    }
}

/// What every rank sent, in one buffer: rank `r`'s bytes are [`Received::from`]`(r)`. Kept
/// between exchanges, it allocates only when a message outgrows the room of earlier ones.
#[derive(Clone, Debug, Default)]
pub struct Received {
    /// The messages, in rank order.
    pub bytes: Vec<u8>,
    /// Where each rank's message starts in `bytes`, and (last) where the last one ends.
    pub bounds: Vec<usize>,
}

impl Received {
    /// The bytes rank `r` sent.
    pub fn from(&self, r: usize) -> &[u8] {
        &self.bytes[self.bounds[r]..self.bounds[r + 1]]
    }

    /// Number of ranks heard from.
    pub fn ranks(&self) -> usize {
        self.bounds.len().saturating_sub(1)
    }

    /// Holds `parts` (one message a rank).
    pub fn set(&mut self, parts: &[Vec<u8>]) {
        self.bytes.clear();
        self.bounds.clear();
        self.bounds.push(0);
        for b in parts {
            self.bytes.extend_from_slice(b);
            self.bounds.push(self.bytes.len());
        }
    }
}

/// Every rank's `words` through [`Comm::all_gather`]: `out[r][k]` is word `k` of rank `r`
/// (the default element-wise reductions).
fn gather_words<C: Comm + ?Sized>(c: &C, words: impl Iterator<Item = u64>) -> Vec<Vec<u64>> {
    let bytes: Vec<u8> = words.flat_map(|w| w.to_le_bytes()).collect();
    c.all_gather(&bytes)
        .iter()
        .map(|b| {
            b.chunks_exact(8)
                .map(|w| u64::from_le_bytes(w.try_into().unwrap()))
                .collect()
        })
        .collect()
}

/// One process.
#[derive(Clone, Copy, Debug, Default)]
pub struct Serial;

impl Comm for Serial {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        vec![mine.to_vec()]
    }
    fn all_to_all(&self, out: &[Vec<u8>]) -> Vec<Vec<u8>> {
        out.to_vec()
    }
    fn exchange_f64(&self, sends: &[(usize, &[f64])], recvs: &mut [(usize, &mut [f64])]) {
        assert!(
            sends.is_empty() && recvs.is_empty(),
            "a single rank has no peers"
        );
    }
    fn max_f64s(&self, _v: &mut [f64]) {}
    fn all_gather_fixed(&self, mine: &[u8], out: &mut [u8]) {
        out.copy_from_slice(mine);
    }
    fn any(&self, v: bool) -> bool {
        v
    }
    fn sum_u64s(&self, _v: &mut [u64]) {}
    fn barrier(&self) {}
}

/// A shared handle on a [`Comm`].
pub type CommRef = Arc<dyn Comm>;

/// The serial handle.
pub fn serial() -> CommRef {
    Arc::new(Serial)
}

/// Little-endian byte writer for messages.
#[derive(Default, Debug)]
pub struct Writer(pub Vec<u8>);

impl Writer {
    /// Appends a u64.
    pub fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends a u32.
    pub fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends an f64.
    pub fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends three f64.
    pub fn vec3(&mut self, v: [f64; 3]) {
        for c in v {
            self.f64(c);
        }
    }
    /// Appends a bool.
    pub fn bool(&mut self, v: bool) {
        self.0.push(v as u8);
    }
}

/// Little-endian byte reader for messages.
#[derive(Debug)]
pub struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    /// Reads `b` from the start.
    pub fn new(b: &'a [u8]) -> Self {
        Reader { b, at: 0 }
    }
    /// `true` when everything was read.
    pub fn done(&self) -> bool {
        self.at >= self.b.len()
    }
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let s: [u8; N] = self.b[self.at..self.at + N]
            .try_into()
            .expect("message ends early");
        self.at += N;
        s
    }
    /// Reads a u64.
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    /// Reads a u32.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    /// Reads an f64.
    pub fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    /// Reads three f64.
    pub fn vec3(&mut self) -> [f64; 3] {
        [self.f64(), self.f64(), self.f64()]
    }
    /// Reads a bool.
    pub fn bool(&mut self) -> bool {
        self.take::<1>()[0] != 0
    }
}

/// Ranks as threads of one process, for tests and for trying decompositions without MPI:
/// [`ThreadComm::group`] makes `n` communicators that talk through shared memory.
pub struct ThreadComm {
    rank: usize,
    shared: Arc<ThreadShared>,
}

struct ThreadShared {
    n: usize,
    barrier: std::sync::Barrier,
    // mailbox[from][to]
    mail: std::sync::Mutex<Vec<Vec<Vec<u8>>>>,
}

impl ThreadComm {
    /// `n` communicators of one group; give one to each thread.
    pub fn group(n: usize) -> Vec<ThreadComm> {
        let shared = Arc::new(ThreadShared {
            n,
            barrier: std::sync::Barrier::new(n),
            mail: std::sync::Mutex::new(vec![vec![Vec::new(); n]; n]),
        });
        (0..n)
            .map(|rank| ThreadComm {
                rank,
                shared: shared.clone(),
            })
            .collect()
    }

    fn swap(&self, out: &[Vec<u8>]) -> Vec<Vec<u8>> {
        let sh = &self.shared;
        {
            let mut m = sh.mail.lock().unwrap();
            for (to, b) in out.iter().enumerate() {
                m[self.rank][to] = b.clone();
            }
        }
        sh.barrier.wait();
        let got = {
            let m = sh.mail.lock().unwrap();
            (0..sh.n).map(|from| m[from][self.rank].clone()).collect()
        };
        sh.barrier.wait();
        got
    }
}

impl Comm for ThreadComm {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.shared.n
    }
    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        self.swap(&vec![mine.to_vec(); self.shared.n])
    }
    fn all_to_all(&self, out: &[Vec<u8>]) -> Vec<Vec<u8>> {
        self.swap(out)
    }
    fn exchange_f64(&self, sends: &[(usize, &[f64])], recvs: &mut [(usize, &mut [f64])]) {
        let mut out = vec![Vec::new(); self.shared.n];
        for (peer, data) in sends {
            out[*peer] = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        }
        let got = self.swap(&out);
        for (peer, buf) in recvs.iter_mut() {
            let b = &got[*peer];
            assert_eq!(
                b.len(),
                8 * buf.len(),
                "exchange size mismatch with rank {peer}"
            );
            for (k, v) in buf.iter_mut().enumerate() {
                *v = f64::from_le_bytes(b[8 * k..8 * k + 8].try_into().unwrap());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the buffered exchanges receive is what the vector ones return, rank by rank,
    /// empty messages included, and a kept buffer holds only the last exchange.
    #[test]
    fn buffered_exchanges_receive_what_the_vector_ones_return() {
        let handles: Vec<_> = ThreadComm::group(3)
            .into_iter()
            .map(|c| {
                std::thread::spawn(move || {
                    let me = c.rank();
                    let out: Vec<Vec<u8>> = (0..3)
                        .map(|to| vec![(10 * me + to) as u8; (me + to) % 3])
                        .collect();
                    let mut r = Received::default();
                    r.set(&[vec![9; 40]]);
                    c.all_to_all_into(&out, &mut r);
                    let plain = c.all_to_all(&out);
                    let mut g = Received::default();
                    c.all_gather_into(&[me as u8; 2], &mut g);
                    (r, plain, g)
                })
            })
            .collect();
        for (me, h) in handles.into_iter().enumerate() {
            let (r, plain, g) = h.join().unwrap();
            assert_eq!(r.ranks(), 3);
            assert_eq!(g.ranks(), 3);
            assert_eq!(plain.len(), 3);
            for (from, sent) in plain.iter().enumerate() {
                assert_eq!(r.from(from), &sent[..]);
                assert_eq!(
                    r.from(from),
                    &vec![(10 * from + me) as u8; (from + me) % 3][..]
                );
                assert_eq!(g.from(from), &[from as u8; 2]);
            }
            assert_eq!(r.bytes.len(), plain.iter().map(Vec::len).sum::<usize>());
        }
    }
}
