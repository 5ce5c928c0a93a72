//! A slice that several rayon tasks write to at disjoint indices.

use std::marker::PhantomData;

/// Shared mutable access to a slice for tasks that write disjoint index ranges.
pub(crate) struct SharedMut<'a, T> {
    ptr: *mut T,
    len: usize,
    _life: PhantomData<&'a mut [T]>,
}

unsafe impl<T: Send> Send for SharedMut<'_, T> {}
unsafe impl<T: Send> Sync for SharedMut<'_, T> {}

impl<'a, T> SharedMut<'a, T> {
    /// Wraps `s`; the borrow lasts as long as the wrapper.
    pub fn new(s: &'a mut [T]) -> Self {
        SharedMut {
            ptr: s.as_mut_ptr(),
            len: s.len(),
            _life: PhantomData,
        }
    }

    /// The sub-slice `start..end`.
    ///
    /// # Safety
    /// No two live sub-slices obtained from the same wrapper may overlap.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn range(&self, start: usize, end: usize) -> &mut [T] {
        assert!(
            start <= end && end <= self.len,
            "SharedMut range out of bounds"
        );
        std::slice::from_raw_parts_mut(self.ptr.add(start), end - start)
    }

    /// Element `k`.
    ///
    /// # Safety
    /// No other live reference to element `k` may exist.
    #[allow(clippy::mut_from_ref)]
    #[inline(always)]
    pub unsafe fn get_mut(&self, k: usize) -> &mut T {
        assert!(k < self.len, "SharedMut index out of bounds");
        &mut *self.ptr.add(k)
    }

    /// Pointer to element 0, for writes whose indices the caller has checked.
    #[inline(always)]
    pub fn as_mut_ptr(&self) -> *mut T {
        self.ptr
    }

    /// Number of elements.
    #[inline(always)]
    pub fn len(&self) -> usize {
        self.len
    }
}

/// Makes room for `n` elements in all, with an eighth more when `v` must grow: sizes that
/// creep up from neighbour build to build (rows, ghosts, pairs of a filling heap) then do
/// not reallocate at every new maximum, so the step loop does not allocate once settled.
pub(crate) fn reserve_roomy<T>(v: &mut Vec<T>, n: usize) {
    if v.capacity() < n {
        v.reserve_exact(n + n / 8 - v.len());
    }
}

/// [`reserve_roomy`] for `n` elements, writing `fill` over the room when it is newly
/// reserved, so that its pages are faulted in now rather than at the first use (a
/// buffer that a later build swaps in; a first write to fresh memory took about 45
/// microseconds a page on the development VM, see docs/performance.md). The length is
/// unchanged.
pub(crate) fn reserve_touched<T: Copy>(v: &mut Vec<T>, n: usize, fill: T) {
    if v.capacity() < n {
        reserve_roomy(v, n);
        for e in v.spare_capacity_mut() {
            e.write(fill);
        }
    }
}

/// `v.resize(n, fill)` after [`reserve_roomy`].
pub(crate) fn resize_roomy<T: Clone>(v: &mut Vec<T>, n: usize, fill: T) {
    reserve_roomy(v, n);
    v.resize(n, fill);
}

/// The first half of a parallel counting sort of `cells` (a cell index per entry, below
/// `ncell`): the entries are cut into contiguous parts (one per thread, up to eight; one
/// below 16,384 entries), and `counts[k][c]` becomes the number of entries of part `k` in
/// cell `c`. Returns the number of parts and the entries per part. A cell then takes its
/// entries part after part, which keeps them in increasing order whatever the number of
/// parts.
pub(crate) fn count_in_parts(
    cells: &[u32],
    ncell: usize,
    counts: &mut Vec<Vec<u32>>,
) -> (usize, usize) {
    let n = cells.len();
    let parts = if n < 16384 {
        1
    } else {
        rayon::current_num_threads().clamp(1, 8)
    };
    let per = n.div_ceil(parts).max(1);
    if counts.len() < parts {
        counts.resize_with(parts, Vec::new);
    }
    crate::awake::for_each_mut(&mut counts[..parts], |k, cnt| {
        cnt.clear();
        resize_roomy(cnt, ncell, 0);
        for &c in &cells[(k * per).min(n)..((k + 1) * per).min(n)] {
            cnt[c as usize] += 1;
        }
    });
    (parts, per)
}

/// `floor(c)` clamped to `0..n` as an index (`0` for NaN): `(c.floor().max(0.0) as
/// usize).min(n - 1)` without `floor`, which is a call into the C library on CPUs the
/// default target does not assume SSE4.1 of (and binning calls it for every particle).
#[inline(always)]
pub(crate) fn cell_index(c: f64, n: usize) -> usize {
    if c >= 0.0 {
        // truncation is the floor of a non-negative number; `as` saturates at +inf
        (c as usize).min(n - 1)
    } else {
        0
    }
}

/// The axes of a grid of `dims` cells from the fewest cells to the most (ties in x, y, z
/// order): the order in which cell numbers vary, fastest first, in the neighbour grid, so
/// that a particle's neighbours across the slowest axis are one layer of the two others
/// away in memory (particles are sorted by cell).
pub(crate) fn axes_fewest_first(dims: [usize; 3]) -> [usize; 3] {
    let mut axes = [0usize, 1, 2];
    axes.sort_by_key(|&a| dims[a]);
    axes
}

/// Uniform numbers in `[0, 1)` from a xorshift generator started at `seed` (nonzero), for
/// tests that need reproducible random input.
#[cfg(test)]
pub(crate) fn unit_numbers(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn parts_count_what_a_serial_count_does() {
        let cells: Vec<u32> = (0..40_000u32).map(|i| (i * 7919) % 97).collect();
        let mut serial = vec![0u32; 97];
        for &c in &cells {
            serial[c as usize] += 1;
        }
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut counts = Vec::new();
            let (parts, per) = pool.install(|| super::count_in_parts(&cells, 97, &mut counts));
            assert_eq!((parts, per), (threads, 40_000usize.div_ceil(threads)));
            for c in 0..97 {
                let sum: u32 = counts[..parts].iter().map(|k| k[c]).sum();
                assert_eq!(sum, serial[c]);
            }
            // part k counts its own slice only
            let first: u32 = counts[0].iter().sum();
            assert_eq!(first as usize, per.min(40_000));
        }
    }

    #[test]
    fn cell_index_is_the_clamped_floor() {
        for &c in &[
            -3.5,
            -1.0,
            -1e-300,
            -0.0,
            0.0,
            1e-300,
            0.5,
            0.999999,
            1.0,
            2.5,
            6.99,
            7.0,
            7.5,
            1e30,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ] {
            let want = (c.floor().max(0.0) as usize).min(7);
            assert_eq!(super::cell_index(c, 8), want, "{c}");
        }
    }

    #[test]
    fn roomy_growth_leaves_an_eighth_spare() {
        let mut v: Vec<u32> = Vec::new();
        super::resize_roomy(&mut v, 800, 7);
        assert_eq!(v.len(), 800);
        assert!(v.iter().all(|&x| x == 7));
        assert!(v.capacity() >= 900);
        // within the capacity: no reallocation
        let (cap, ptr) = (v.capacity(), v.as_ptr());
        super::resize_roomy(&mut v, 890, 1);
        assert_eq!((v.capacity(), v.as_ptr()), (cap, ptr));
        assert_eq!(v.len(), 890);
    }
}
