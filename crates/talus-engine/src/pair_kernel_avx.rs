// The vector kernels of the pair kernel, compiled twice (see `pair_kernel.rs`): in
// `pair_kernel::avx2` with AVX2, in `pair_kernel::avx512` with AVX2 and the AVX-512
// F and VL extensions, which give the same 256-bit code 32 vector registers instead of
// 16. `simd_fn!` adds the module's `#[target_feature]` to each function. The operations
// are the same in both, so they give the same bits.

simd_fn! {
    /// Pass 1 over the chunk's pairs `p0..p1`, four at a time: gathers of the positions,
    /// `|d|^2` and the test in vector lanes (the same operations as [`test_pair`], so the
    /// same bits: the shift term is applied to all four lanes when one is a ghost pair,
    /// which leaves the lanes of two locals exact, their shifts being +0), then the
    /// touching lanes compress-stored to the end of `t` with a permutation from a table.
    /// Returns the first pair not done (fewer than four remain) and the list length.
    ///
    /// # Safety
    /// As [`pair_rows_chunk`]; the CPU must have AVX2 and `t` room for `p1 - p0 + 4`
    /// entries.
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn find_touching_avx2(
        p: &KernelView,
        rows: &Rows,
        first: usize,
        p0: usize,
        p1: usize,
        hist: &mut [Vec3],
        live: &mut [bool],
        lower: &SharedMut<PairForce>,
        t: &mut Touching<'_>,
    ) -> (usize, usize) {
        use std::arch::x86_64::*;
        debug_assert!(t.q.len() >= p1 - p0 + 4 && live.len() == p1 - p0 && hist.len() == p1 - p0);
        use crate::simd::{compress_store_u32, COMPRESS};
        let (wide, bytes) = (&COMPRESS.0, &COMPRESS.2);
        let (xb, sb) = (p.x.as_ptr() as *const f64, p.shift.as_ptr() as *const f64);
        let three = |v: __m128i| _mm_add_epi32(_mm_add_epi32(v, v), v);
        let lanes = _mm_setr_epi32(0, 1, 2, 3);
        let first_v = _mm_set1_epi32(first as i32);
        let mut n = 0usize;
        let mut q = p0;
        while q + 4 <= p1 {
            // partners' positions of a later group, scattered over memory
            if q + AHEAD_TEST + 4 <= p1 {
                for l in q + AHEAD_TEST..q + AHEAD_TEST + 4 {
                    let j = *rows.partner.get_unchecked(l) as usize;
                    _mm_prefetch::<_MM_HINT_T0>(p.x.as_ptr().add(j) as *const i8);
                }
            }
            let iv = _mm_loadu_si128(rows.owner[q..q + 4].as_ptr() as *const __m128i);
            let jv = _mm_loadu_si128(rows.partner[q..q + 4].as_ptr() as *const __m128i);
            let (i3, j3) = (three(iv), three(jv));
            let mut d: [__m256d; 3] = std::array::from_fn(|a| {
                _mm256_sub_pd(
                    _mm256_i32gather_pd::<8>(xb.add(a), i3),
                    _mm256_i32gather_pd::<8>(xb.add(a), j3),
                )
            });
            let ghosts = (rows.ghost[q..q + 4].as_ptr() as *const u32).read_unaligned();
            if ghosts != 0 {
                for (a, d) in d.iter_mut().enumerate() {
                    let (si, sj) = (
                        _mm256_i32gather_pd::<8>(sb.add(a), i3),
                        _mm256_i32gather_pd::<8>(sb.add(a), j3),
                    );
                    *d = _mm256_sub_pd(*d, _mm256_sub_pd(sj, si));
                }
            }
            let rsq = _mm256_add_pd(
                _mm256_add_pd(_mm256_mul_pd(d[0], d[0]), _mm256_mul_pd(d[1], d[1])),
                _mm256_mul_pd(d[2], d[2]),
            );
            let hit = _mm256_cmp_pd::<_CMP_LT_OQ>(rsq, _mm256_loadu_pd(rows.cut_sq[q..q + 4].as_ptr()));
            let bits = _mm256_movemask_pd(hit) as usize;
            // compress-store: all four lanes are written, the touching ones first
            let pw = _mm256_loadu_si256(wide[bits].as_ptr() as *const __m256i);
            let pack = |v: __m256d| _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(v), pw));
            _mm256_storeu_pd(t.dx[n..n + 4].as_mut_ptr(), pack(d[0]));
            _mm256_storeu_pd(t.dy[n..n + 4].as_mut_ptr(), pack(d[1]));
            _mm256_storeu_pd(t.dz[n..n + 4].as_mut_ptr(), pack(d[2]));
            _mm256_storeu_pd(t.rsq[n..n + 4].as_mut_ptr(), pack(rsq));
            let qv = _mm_add_epi32(_mm_set1_epi32(q as i32), lanes);
            compress_store_u32(t.q[n..n + 4].as_mut_ptr(), qv, bits);
            compress_store_u32(t.j[n..n + 4].as_mut_ptr(), jv, bits);
            n += compress_store_u32(t.k[n..n + 4].as_mut_ptr(), _mm_sub_epi32(iv, first_v), bits);
            // "may be nonzero" flags: the new ones are the hits; pairs that were live and
            // are now apart (rare) get their zeroes
            let h = q - p0;
            let flags = live[h..h + 4].as_mut_ptr() as *mut u32;
            let was = flags.read_unaligned();
            let now = bytes[bits];
            if was & !now != 0 {
                for l in 0..4 {
                    if (was & !now) >> (8 * l) & 1 != 0 {
                        hist[h + l] = ZERO;
                        *lower.get_mut(rows.partner_pos[q + l] as usize) = PairForce::default();
                    }
                }
            }
            flags.write_unaligned(now);
            q += 4;
        }
        (q, n)
    }
}

simd_fn! {
    /// Pass 2 in groups of four touching pairs with AVX2 ([`contact_group_avx2`]); returns
    /// how many pairs it did (a multiple of four), the rest being left to the scalar path.
    /// Groups with a law without history are done by [`contact_scalar`].
    ///
    /// # Safety
    /// The CPU must have AVX2; `t` must hold the `n_touch` touching pairs of this chunk
    /// found by [`find_touching`]; the lists must be consistent (as built by
    /// `NeighborList::build`) and their indices fit 32-bit gather offsets.
    pub(super) unsafe fn contacts_avx2(
        c: &Chunk,
        t: &Touching<'_>,
        n_touch: usize,
        out: &mut Sums,
    ) -> usize {
        let (p, table, rows) = (c.p, c.table, c.rows);
        // One law for every pair of types (the usual case): its coefficients are broadcast
        // once, and no pair's law is looked up.
        let len = t.q.len();
        assert!(
            n_touch <= len
                && [
                    t.k.len(),
                    t.j.len(),
                    t.dx.len(),
                    t.dy.len(),
                    t.dz.len(),
                    t.rsq.len()
                ] == [len; 6]
        );
        let c0 = &table.params[0];
        let uniform = table.params.iter().all(|l| l == c0) && c0.model.has_history();
        let broadcast = LawLanes::new([c0; 4]);
        let mut m = 0;
        while m + 4 <= n_touch {
            let q: [usize; 4] = std::array::from_fn(|l| *t.q.get_unchecked(m + l) as usize);
            let law = if uniform {
                broadcast
            } else {
                let laws = q.map(|q| &table.params[rows.statics[q].law as usize]);
                if laws.iter().any(|l| !l.model.has_history()) {
                    for l in m..m + 4 {
                        contact_scalar(c, t, l, out);
                    }
                    m += 4;
                    continue;
                }
                LawLanes::new(laws)
            };
            // the partners of a later group are fetched meanwhile (their states are
            // scattered over memory, which the gathers would otherwise wait for)
            if m + AHEAD + 4 <= n_touch {
                use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
                for l in m + AHEAD..m + AHEAD + 4 {
                    let j = *t.j.get_unchecked(l) as usize;
                    _mm_prefetch::<_MM_HINT_T0>(p.v.as_ptr().add(j) as *const i8);
                    _mm_prefetch::<_MM_HINT_T0>(p.omega.as_ptr().add(j) as *const i8);
                    let q = *t.q.get_unchecked(l) as usize;
                    let pp = *rows.partner_pos.get_unchecked(q) as usize;
                    _mm_prefetch::<_MM_HINT_T0>(out.lower.as_mut_ptr().add(pp) as *const i8);
                }
            }
            contact_group_avx2(c, &law, t, m, out);
            m += 4;
        }
        m
    }
}

/// The coefficients of four pairs' laws, lane by lane (`limit`, `hertz`: all-ones lanes
/// where `limit_damping` is set, where the law is `HertzHistory`).
#[derive(Clone, Copy)]
struct LawLanes {
    kn: std::arch::x86_64::__m256d,
    kt: std::arch::x86_64::__m256d,
    gamma_n: std::arch::x86_64::__m256d,
    gamma_t: std::arch::x86_64::__m256d,
    mu: std::arch::x86_64::__m256d,
    limit: std::arch::x86_64::__m256d,
    hertz: std::arch::x86_64::__m256d,
}

impl LawLanes {
    simd_fn! {
        #[inline]
        fn new(c: [&crate::contact::ContactParams; 4]) -> Self {
            use std::arch::x86_64::*;
            let f = |g: fn(&crate::contact::ContactParams) -> f64| {
                _mm256_setr_pd(g(c[0]), g(c[1]), g(c[2]), g(c[3]))
            };
            let b = |g: fn(&crate::contact::ContactParams) -> bool| {
                let m = |l: usize| -(g(c[l]) as i64);
                _mm256_castsi256_pd(_mm256_setr_epi64x(m(0), m(1), m(2), m(3)))
            };
            LawLanes {
                kn: f(|c| c.kn),
                kt: f(|c| c.kt),
                gamma_n: f(|c| c.gamma_n),
                gamma_t: f(|c| c.gamma_t),
                mu: f(|c| c.mu),
                limit: b(|c| c.limit_damping),
                hertz: b(|c| c.model == ContactModel::HertzHistory),
            }
        }
    }
}

simd_fn! {
    /// Pass 2 for the four touching pairs `m..m + 4` of `t` in the lanes of AVX2 vectors,
    /// operation for operation as [`contact_scalar`] (see `ContactGeometry::pair`,
    /// `hertz_history::force` and `history_contact`, whose lines are mirrored in order).
    /// The two history laws share one path (Hooke's Hertz factor is 1, and multiplying by
    /// 1 is exact); the branches of the law become masks: `limit_damping`, the Coulomb
    /// test (LAMMPS' `sqrt(|f_s|^2) > fn`, whose outcome the scalar path's test on the
    /// squares reproduces) and the sliding rescale, whose lanes are computed for all four
    /// pairs, without a branch, and blended in where they apply.
    ///
    /// # Safety
    /// As [`contacts_avx2`], with `m + 4 <= n_touch` and history laws in all four lanes.
    #[inline]
    unsafe fn contact_group_avx2(
        c: &Chunk,
        law: &LawLanes,
        t: &Touching<'_>,
        m: usize,
        out: &mut Sums,
    ) {
        let Chunk {
            p,
            rows,
            first,
            update,
            dt,
            ..
        } = *c;
        let (hist, lower, fc, tc, st, worst) = out.parts();
        use crate::simd::{load3, store3, transpose4};
        use std::arch::x86_64::*;
        macro_rules! add {
            ($a:expr, $b:expr) => {
                _mm256_add_pd($a, $b)
            };
        }
        macro_rules! sub {
            ($a:expr, $b:expr) => {
                _mm256_sub_pd($a, $b)
            };
        }
        macro_rules! mul {
            ($a:expr, $b:expr) => {
                _mm256_mul_pd($a, $b)
            };
        }
        macro_rules! div {
            ($a:expr, $b:expr) => {
                _mm256_div_pd($a, $b)
            };
        }
        let LawLanes {
            kn,
            kt,
            gamma_n,
            gamma_t,
            mu,
            limit,
            hertz,
        } = *law;
        let p0 = rows.pair_start[first] as usize;
        // indices: pairs q, owners k (in the chunk) and i (slots), partners j, histories h
        // (`Touching` keeps its vectors the same length, checked once by the caller)
        let (tq, tk) = (t.q.get_unchecked(m..m + 4), t.k.get_unchecked(m..m + 4));
        let qv = _mm_loadu_si128(tq.as_ptr() as *const __m128i);
        let kv = _mm_loadu_si128(tk.as_ptr() as *const __m128i);
        let iv = _mm_add_epi32(kv, _mm_set1_epi32(first as i32));
        let jv = _mm_loadu_si128(t.j.as_ptr().add(m) as *const __m128i);
        let hv = _mm_sub_epi32(qv, _mm_set1_epi32(p0 as i32));
        let ppv = _mm_i32gather_epi32::<4>(rows.partner_pos.as_ptr() as *const i32, qv);
        let three = |v: __m128i| _mm_add_epi32(_mm_add_epi32(v, v), v);
        let (i3, j3, h3) = (three(iv), three(jv), three(hv));
        // PairStatic is #[repr(C)] { meff, law }: two f64 per pair; the radii are the
        // particles'
        let q2 = _mm_slli_epi32::<1>(qv);
        let sb = rows.statics.as_ptr() as *const f64;
        let meff = _mm256_i32gather_pd::<8>(sb, q2);
        let radi = _mm256_i32gather_pd::<8>(p.radius.as_ptr(), iv);
        let radj = _mm256_i32gather_pd::<8>(p.radius.as_ptr(), jv);
        let vec3 = |base: *const Vec3, idx: __m128i| {
            let b = base as *const f64;
            [
                _mm256_i32gather_pd::<8>(b, idx),
                _mm256_i32gather_pd::<8>(b.add(1), idx),
                _mm256_i32gather_pd::<8>(b.add(2), idx),
            ]
        };
        let vi = vec3(p.v.as_ptr(), i3);
        let vj = vec3(p.v.as_ptr(), j3);
        let wi = vec3(p.omega.as_ptr(), i3);
        let wj = vec3(p.omega.as_ptr(), j3);
        let mut s = vec3(hist.as_ptr(), h3);
        let dx = [
            _mm256_loadu_pd(t.dx.as_ptr().add(m)),
            _mm256_loadu_pd(t.dy.as_ptr().add(m)),
            _mm256_loadu_pd(t.dz.as_ptr().add(m)),
        ];
        let rsq = _mm256_loadu_pd(t.rsq.as_ptr().add(m));
        let one = _mm256_set1_pd(1.0);
        let zero = _mm256_setzero_pd();
        let sign = _mm256_set1_pd(-0.0);

        // ContactGeometry::pair
        let r = _mm256_sqrt_pd(rsq);
        let rinv = div!(one, r);
        let rsqinv = div!(one, rsq);
        let vr = [sub!(vi[0], vj[0]), sub!(vi[1], vj[1]), sub!(vi[2], vj[2])];
        let vnnr = add!(
            add!(mul!(vr[0], dx[0]), mul!(vr[1], dx[1])),
            mul!(vr[2], dx[2])
        );
        let vn: [__m256d; 3] = std::array::from_fn(|a| mul!(mul!(dx[a], vnnr), rsqinv));
        let vt: [__m256d; 3] = std::array::from_fn(|a| sub!(vr[a], vn[a]));
        let wr: [__m256d; 3] =
            std::array::from_fn(|a| mul!(add!(mul!(radi, wi[a]), mul!(radj, wj[a])), rinv));
        let vtr = [
            sub!(vt[0], sub!(mul!(dx[2], wr[1]), mul!(dx[1], wr[2]))),
            sub!(vt[1], sub!(mul!(dx[0], wr[2]), mul!(dx[2], wr[0]))),
            sub!(vt[2], sub!(mul!(dx[1], wr[0]), mul!(dx[0], wr[1]))),
        ];
        let radsum = add!(radi, radj);
        let overlap = sub!(radsum, r);
        // the Hertz factor, 1 for Hooke
        let polyhertz = _mm256_blendv_pd(
            one,
            _mm256_sqrt_pd(div!(mul!(mul!(overlap, radi), radj), radsum)),
            hertz,
        );

        // hertz_history::force (hooke_history::force without the factor)
        let damp = mul!(mul!(mul!(meff, gamma_n), vnnr), rsqinv);
        let mut ccel = sub!(mul!(mul!(kn, overlap), rinv), damp);
        ccel = mul!(ccel, polyhertz);
        let clamp = _mm256_and_pd(limit, _mm256_cmp_pd::<_CMP_LT_OQ>(ccel, zero));
        ccel = _mm256_andnot_pd(clamp, ccel);

        // history_contact
        if update {
            let dtv = _mm256_set1_pd(dt);
            s = std::array::from_fn(|a| add!(s[a], mul!(vtr[a], dtv)));
        }
        let shrmag2 = add!(add!(mul!(s[0], s[0]), mul!(s[1], s[1])), mul!(s[2], s[2]));
        let rsht = mul!(
            add!(
                add!(mul!(s[0], dx[0]), mul!(s[1], dx[1])),
                mul!(s[2], dx[2])
            ),
            rsqinv
        );
        if update {
            s = std::array::from_fn(|a| sub!(s[a], mul!(rsht, dx[a])));
        }
        let mgt = mul!(meff, gamma_t);
        let neg_polyhertz = _mm256_xor_pd(polyhertz, sign);
        let mut fs: [__m256d; 3] =
            std::array::from_fn(|a| mul!(neg_polyhertz, add!(mul!(kt, s[a]), mul!(mgt, vtr[a]))));
        let fsmag2 = add!(
            add!(mul!(fs[0], fs[0]), mul!(fs[1], fs[1])),
            mul!(fs[2], fs[2])
        );
        let fn_ = mul!(mu, _mm256_andnot_pd(sign, mul!(ccel, r)));
        // LAMMPS' test, sqrt(|f_s|^2) > fn, in every lane (the scalar path's shortcut on
        // the squares has the same outcome; here the root is taken for all four lanes, and
        // the rescale below computed for all four and blended in: a branch on "some lane
        // slides", true for about half of the groups, mispredicted often enough to cost
        // more than the root and the divisions)
        let fsmag = _mm256_sqrt_pd(fsmag2);
        let sliding = _mm256_cmp_pd::<_CMP_GT_OQ>(fsmag, fn_);
        let nonzero = _mm256_cmp_pd::<_CMP_NEQ_UQ>(shrmag2, zero);
        let rescale = _mm256_and_pd(sliding, nonzero);
        let cancel = _mm256_andnot_pd(nonzero, sliding);
        let ratio = div!(fn_, fsmag);
        for a in 0..3 {
            let c = div!(mul!(mgt, vtr[a]), kt);
            s[a] = _mm256_blendv_pd(s[a], sub!(mul!(ratio, add!(s[a], c)), c), rescale);
            fs[a] = _mm256_andnot_pd(cancel, _mm256_blendv_pd(fs[a], mul!(fs[a], ratio), rescale));
        }
        let f: [__m256d; 3] = std::array::from_fn(|a| add!(mul!(dx[a], ccel), fs[a]));
        let tor = [
            mul!(rinv, sub!(mul!(dx[1], fs[2]), mul!(dx[2], fs[1]))),
            mul!(rinv, sub!(mul!(dx[2], fs[0]), mul!(dx[0], fs[2]))),
            mul!(rinv, sub!(mul!(dx[0], fs[1]), mul!(dx[1], fs[0]))),
        ];
        let rt: [__m256d; 3] = std::array::from_fn(|a| mul!(radi, tor[a]));

        // Scatter, lane by lane in row order. Lanes are turned into records by 4x4
        // transposes: (f, t_x) and (t_y, t_z) make the 48-byte force entry; the owner sums
        // are read-modify-writes of three doubles (as 2 + 1), so that lanes of one owner
        // chain through memory in order.
        let [fl, rl, sl] = [
            [f[0], f[1], f[2], tor[0]],
            [rt[0], rt[1], rt[2], zero],
            [s[0], s[1], s[2], zero],
        ]
        .map(|v| transpose4(v));
        let tyz = [
            _mm256_unpacklo_pd(tor[1], tor[2]),
            _mm256_unpackhi_pd(tor[1], tor[2]),
        ];
        let k: [usize; 4] = std::array::from_fn(|l| tk[l] as usize);
        let h: [usize; 4] = std::array::from_fn(|l| tq[l] as usize - p0);
        let pp = [
            _mm_extract_epi32::<0>(ppv),
            _mm_extract_epi32::<1>(ppv),
            _mm_extract_epi32::<2>(ppv),
            _mm_extract_epi32::<3>(ppv),
        ];
        let (fcp, tcp, hp, lp) = (
            fc.as_mut_ptr() as *mut f64,
            tc.as_mut_ptr() as *mut f64,
            hist.as_mut_ptr() as *mut f64,
            lower.as_mut_ptr(),
        );
        for l in 0..4 {
            debug_assert!(k[l] < fc.len() && h[l] < hist.len() && (pp[l] as usize) < lower.len());
            let e = lp.add(pp[l] as u32 as usize) as *mut f64;
            _mm256_storeu_pd(e, fl[l]);
            let yz = if l % 2 == 0 { tyz[0] } else { tyz[1] };
            _mm_storeu_pd(
                e.add(4),
                if l < 2 {
                    _mm256_castpd256_pd128(yz)
                } else {
                    _mm256_extractf128_pd::<1>(yz)
                },
            );
            store3(hp.add(3 * h[l]), sl[l]);
            let (fk, tk) = (fcp.add(3 * k[l]), tcp.add(3 * k[l]));
            store3(fk, add!(load3(fk), fl[l]));
            store3(tk, sub!(load3(tk), rl[l]));
        }
        // overlaps: the test with the group's starting `worst` lets through every lane the
        // exact sequential test could accept (`worst` only grows)
        let thresh = mul!(
            mul!(_mm256_set1_pd(*worst), _mm256_set1_pd(2.0)),
            _mm256_min_pd(radi, radj)
        );
        if _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NLE_UQ>(overlap, thresh)) != 0 {
            let out = |v: __m256d| {
                let mut o = [0.0f64; 4];
                _mm256_storeu_pd(o.as_mut_ptr(), v);
                o
            };
            let (ov, ri, rj) = (out(overlap), out(radi), out(radj));
            for l in 0..4 {
                track_overlap(
                    p,
                    rows,
                    st,
                    worst,
                    ov[l],
                    ri[l],
                    rj[l],
                    first + k[l],
                    h[l] + p0,
                );
            }
        }
    }
}
