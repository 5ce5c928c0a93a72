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
