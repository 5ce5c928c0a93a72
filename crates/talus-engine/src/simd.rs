//! Small AVX2 helpers shared by the vector kernels (`pair_kernel`, `neighbor`).
//!
//! Every kernel that uses them is compiled with `#[target_feature(enable = "avx2")]`,
//! chosen at run time, and has a scalar twin giving the same bits.

/// Whether the AVX2 kernels are used: the CPU has AVX2, and `TALUS_SCALAR` is not set in
/// the environment (a switch to check that the scalar kernels give the same bits).
pub(crate) fn use_avx2() -> bool {
    static USE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *USE.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            std::is_x86_feature_detected!("avx2") && std::env::var_os("TALUS_SCALAR").is_none()
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    })
}

/// Which vector kernels run: none, AVX2, or the AVX2 kernels compiled with AVX-512 F and
/// VL (32 vector registers). All give the same bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Level {
    /// Scalar code only.
    Scalar,
    /// AVX2 kernels.
    Avx2,
    /// AVX2 kernels with the AVX-512 F and VL registers.
    Avx512,
}

/// The vector level of the pair kernel: [`Level::Scalar`] without AVX2 or with
/// `TALUS_SCALAR` set, [`Level::Avx2`] without AVX-512 F and VL or with `TALUS_NO_AVX512`
/// set (switches to check that every level gives the same bits), else [`Level::Avx512`].
pub(crate) fn level() -> Level {
    static LEVEL: std::sync::OnceLock<Level> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        if !use_avx2() {
            return Level::Scalar;
        }
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512vl")
                && std::env::var_os("TALUS_NO_AVX512").is_none()
            {
                return Level::Avx512;
            }
        }
        Level::Avx2
    })
}

/// For a 4-bit mask of lanes: the `_mm256_permutevar8x32` indices that move the 64-bit
/// lanes set in the mask to the front, in order; the same for 32-bit lanes; and the mask
/// as four bytes 0 or 1 (`bool`s). A compress-store writes all four lanes and advances
/// by the number of bits set.
pub(crate) const COMPRESS: ([[i32; 8]; 16], [[i32; 8]; 16], [u32; 16]) = {
    let mut wide = [[0i32; 8]; 16];
    let mut narrow = [[0i32; 8]; 16];
    let mut bytes = [0u32; 16];
    let mut bits = 0;
    while bits < 16 {
        let mut o = 0;
        let mut l: i32 = 0;
        while l < 4 {
            if bits & (1 << l) != 0 {
                wide[bits][2 * o] = 2 * l;
                wide[bits][2 * o + 1] = 2 * l + 1;
                narrow[bits][o] = l;
                bytes[bits] |= 1 << (8 * l);
                o += 1;
            }
            l += 1;
        }
        bits += 1;
    }
    (wide, narrow, bytes)
};

#[cfg(target_arch = "x86_64")]
pub(crate) use x86::*;

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::COMPRESS;
    use std::arch::x86_64::*;

    /// Stores the 32-bit lanes of `v` selected by `bits` (a 4-bit mask) to `out[0..]`,
    /// in order; writes four lanes. Returns the number stored.
    ///
    /// # Safety
    /// AVX2; `out` must have room for four `u32`.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn compress_store_u32(out: *mut u32, v: __m128i, bits: usize) -> usize {
        let perm = _mm256_loadu_si256(COMPRESS.1[bits].as_ptr() as *const __m256i);
        let packed = _mm256_permutevar8x32_epi32(_mm256_castsi128_si256(v), perm);
        _mm_storeu_si128(out as *mut __m128i, _mm256_castsi256_si128(packed));
        bits.count_ones() as usize
    }

    /// Rows `v[0..4]` of a 4x4 matrix of lanes to its columns.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn transpose4(v: [__m256d; 4]) -> [__m256d; 4] {
        let (a, b) = (
            _mm256_unpacklo_pd(v[0], v[1]),
            _mm256_unpackhi_pd(v[0], v[1]),
        );
        let (c, d) = (
            _mm256_unpacklo_pd(v[2], v[3]),
            _mm256_unpackhi_pd(v[2], v[3]),
        );
        [
            _mm256_permute2f128_pd::<0x20>(a, c),
            _mm256_permute2f128_pd::<0x20>(b, d),
            _mm256_permute2f128_pd::<0x31>(a, c),
            _mm256_permute2f128_pd::<0x31>(b, d),
        ]
    }

    /// The three doubles at `p` into lanes 0..3 (lane 3 zero).
    ///
    /// # Safety
    /// AVX2; `p..p + 3` readable.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn load3(p: *const f64) -> __m256d {
        _mm256_insertf128_pd::<1>(
            _mm256_castpd128_pd256(_mm_loadu_pd(p)),
            _mm_load_sd(p.add(2)),
        )
    }

    /// Lanes 0..3 of `v` to the three doubles at `p`.
    ///
    /// # Safety
    /// AVX2; `p..p + 3` writable.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn store3(p: *mut f64, v: __m256d) {
        _mm_storeu_pd(p, _mm256_castpd256_pd128(v));
        _mm_store_sd(p.add(2), _mm256_extractf128_pd::<1>(v));
    }
}
