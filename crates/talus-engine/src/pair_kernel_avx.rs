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
        let (coded, tb) = (!rows.shift_table.is_empty(), rows.shift_table.as_ptr() as *const f64);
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
            if ghosts != 0 && coded {
                // the pairs' shift differences `s_j - s_i` from the build's small table
                let codes = (rows.shift_code[q..q + 4].as_ptr() as *const i32).read_unaligned();
                let c3 = three(_mm_cvtepu8_epi32(_mm_cvtsi32_si128(codes)));
                for (a, d) in d.iter_mut().enumerate() {
                    *d = _mm256_sub_pd(*d, _mm256_i32gather_pd::<8>(tb.add(a), c3));
                }
            } else if ghosts != 0 {
                // (the partners' shifts at their own slots, their states at their sources')
                let image = _mm_loadu_si128(rows.partner_image[q..q + 4].as_ptr() as *const __m128i);
                let g3 = three(image);
                for (a, d) in d.iter_mut().enumerate() {
                    let (si, sj) = (
                        _mm256_i32gather_pd::<8>(sb.add(a), i3),
                        _mm256_i32gather_pd::<8>(sb.add(a), g3),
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
    /// Pass 2 in groups of four touching pairs with AVX2 ([`contact_compute2_avx2`]); returns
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
        let p0 = rows.pair_start[c.first] as usize;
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
        // the laws of the group of four from touching pair `m` on, in a table of several
        // (none when one of them has no history: that group is done by the scalar path)
        let mixed_law = |m: usize| {
            let q: [usize; 4] = std::array::from_fn(|l| *t.q.get_unchecked(m + l) as usize);
            let laws = q.map(|q| &table.params[rows.law[q] as usize]);
            if laws.iter().any(|l| !l.model.has_history()) {
                None
            } else {
                Some(LawLanes::new(laws))
            }
        };
        let mut m = 0;
        let (mut law_a, mut law_b) = (broadcast, broadcast);
        while m + 4 <= n_touch {
            // two groups at a time where there are two with history laws (computed
            // together, so that their chains of roots and divisions overlap, then
            // scattered in row order; each group reads only its own pairs' histories),
            // else one (computed twice); one law is the same reference twice, so that the
            // compiler keeps its coefficients once
            let both = if uniform {
                m + 8 <= n_touch
            } else {
                let Some(la) = mixed_law(m) else {
                    for l in m..m + 4 {
                        contact_scalar(c, t, l, out);
                    }
                    m += 4;
                    continue;
                };
                law_a = la;
                match if m + 8 <= n_touch { mixed_law(m + 4) } else { None } {
                    Some(lb) => {
                        law_b = lb;
                        true
                    }
                    None => {
                        law_b = la;
                        false
                    }
                }
            };
            let laws = if uniform {
                [&broadcast, &broadcast]
            } else {
                [&law_a, &law_b]
            };
            // the partners of later groups are fetched meanwhile (their states are
            // scattered over memory, which the gathers would otherwise wait for)
            if m + AHEAD + 8 <= n_touch {
                use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
                for l in m + AHEAD..m + AHEAD + 8 {
                    let j = *t.j.get_unchecked(l) as usize;
                    _mm_prefetch::<_MM_HINT_T0>(p.v.as_ptr().add(j) as *const i8);
                    _mm_prefetch::<_MM_HINT_T0>(p.omega.as_ptr().add(j) as *const i8);
                    let q = *t.q.get_unchecked(l) as usize;
                    let pp = rows.entry(q, j);
                    _mm_prefetch::<_MM_HINT_T0>(out.lower.as_mut_ptr().add(pp) as *const i8);
                    // the pairs' own records, first read here (pass 1 reads others)
                    _mm_prefetch::<_MM_HINT_T0>(rows.meff.as_ptr().add(q) as *const i8);
                    _mm_prefetch::<_MM_HINT_T0>(out.hist.as_ptr().add(q - p0) as *const i8);
                }
            }
            let mb = if both { m + 4 } else { m };
            let [ga, gb] = contact_compute2_avx2(c, laws, t, [m, mb], out.hist);
            contact_scatter_avx2(c, t, m, &ga, out);
            if both {
                contact_scatter_avx2(c, t, m + 4, &gb, out);
                m += 8;
            } else {
                m += 4;
            }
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

/// What the contact law gives four pairs, lane by lane: force, torque vector, the owner's
/// torque (`R_i t`), new histories, overlaps, radii and the pairs' partner positions.
#[derive(Clone, Copy)]
struct Group {
    f: [std::arch::x86_64::__m256d; 3],
    tor: [std::arch::x86_64::__m256d; 3],
    rt: [std::arch::x86_64::__m256d; 3],
    s: [std::arch::x86_64::__m256d; 3],
    overlap: std::arch::x86_64::__m256d,
    radi: std::arch::x86_64::__m256d,
    radj: std::arch::x86_64::__m256d,
    ppv: std::arch::x86_64::__m128i,
}

simd_fn! {
    /// Pass 2's contact law for the two groups of four touching pairs of `t` from `m[0]`
    /// and `m[1]` on (with laws `law[0]`, `law[1]`) in the lanes of AVX2 vectors, operation
    /// for operation as [`contact_scalar`] (see `ContactGeometry::pair`,
    /// `hertz_history::force` and `history_contact`, whose lines are mirrored in order),
    /// every operation done for the one group and then the other, so that their long
    /// chains of roots and divisions are in flight together. The two history laws share
    /// one path (Hooke's Hertz factor is 1, and multiplying by 1 is exact); the branches of
    /// the law become masks: `limit_damping`, the Coulomb test (LAMMPS' `sqrt(|f_s|^2) >
    /// fn`, whose outcome the scalar path's test on the squares reproduces) and the sliding
    /// rescale, computed for all lanes, without a branch, and blended in where they apply.
    ///
    /// # Safety
    /// As [`contacts_avx2`], with `m[g] + 4 <= n_touch` and history laws in all lanes.
    #[inline]
    unsafe fn contact_compute2_avx2(
        c: &Chunk,
        law: [&LawLanes; 2],
        t: &Touching<'_>,
        m: [usize; 2],
        hist: &[Vec3],
    ) -> [Group; 2] {
        let Chunk {
            p,
            rows,
            first,
            update,
            dt,
            ..
        } = *c;
        use std::arch::x86_64::*;
        type P = [__m256d; 2];
        let add = |a: P, b: P| -> P { [_mm256_add_pd(a[0], b[0]), _mm256_add_pd(a[1], b[1])] };
        let sub = |a: P, b: P| -> P { [_mm256_sub_pd(a[0], b[0]), _mm256_sub_pd(a[1], b[1])] };
        let mul = |a: P, b: P| -> P { [_mm256_mul_pd(a[0], b[0]), _mm256_mul_pd(a[1], b[1])] };
        let div = |a: P, b: P| -> P { [_mm256_div_pd(a[0], b[0]), _mm256_div_pd(a[1], b[1])] };
        let sqrt = |a: P| -> P { [_mm256_sqrt_pd(a[0]), _mm256_sqrt_pd(a[1])] };
        let and = |a: P, b: P| -> P { [_mm256_and_pd(a[0], b[0]), _mm256_and_pd(a[1], b[1])] };
        let andnot =
            |a: P, b: P| -> P { [_mm256_andnot_pd(a[0], b[0]), _mm256_andnot_pd(a[1], b[1])] };
        let xor = |a: P, b: P| -> P { [_mm256_xor_pd(a[0], b[0]), _mm256_xor_pd(a[1], b[1])] };
        let blendv = |a: P, b: P, k: P| -> P {
            [
                _mm256_blendv_pd(a[0], b[0], k[0]),
                _mm256_blendv_pd(a[1], b[1], k[1]),
            ]
        };
        let lt = |a: P, b: P| -> P {
            [
                _mm256_cmp_pd::<_CMP_LT_OQ>(a[0], b[0]),
                _mm256_cmp_pd::<_CMP_LT_OQ>(a[1], b[1]),
            ]
        };
        let gt = |a: P, b: P| -> P {
            [
                _mm256_cmp_pd::<_CMP_GT_OQ>(a[0], b[0]),
                _mm256_cmp_pd::<_CMP_GT_OQ>(a[1], b[1]),
            ]
        };
        let neq = |a: P, b: P| -> P {
            [
                _mm256_cmp_pd::<_CMP_NEQ_UQ>(a[0], b[0]),
                _mm256_cmp_pd::<_CMP_NEQ_UQ>(a[1], b[1]),
            ]
        };
        let two = |x: __m256d| -> P { [x, x] };
        let [la, lb] = law;
        let kn = [la.kn, lb.kn];
        let kt = [la.kt, lb.kt];
        let gamma_n = [la.gamma_n, lb.gamma_n];
        let gamma_t = [la.gamma_t, lb.gamma_t];
        let mu = [la.mu, lb.mu];
        let limit = [la.limit, lb.limit];
        let hertz = [la.hertz, lb.hertz];
        let p0 = rows.pair_start[first] as usize;
        // indices of each group: pairs q, owners i (slots), partners j, histories h
        let three = |v: __m128i| _mm_add_epi32(_mm_add_epi32(v, v), v);
        let index = |g: usize| {
            let mg = m[g];
            let qv = _mm_loadu_si128(t.q.as_ptr().add(mg) as *const __m128i);
            let kv = _mm_loadu_si128(t.k.as_ptr().add(mg) as *const __m128i);
            let iv = _mm_add_epi32(kv, _mm_set1_epi32(first as i32));
            let jv = _mm_loadu_si128(t.j.as_ptr().add(mg) as *const __m128i);
            let hv = _mm_sub_epi32(qv, _mm_set1_epi32(p0 as i32));
            let ppv = _mm_i32gather_epi32::<4>(rows.partner_pos.as_ptr() as *const i32, qv);
            // (the entry's offset in this loop, by the partner's chunk: `crate::entries`)
            let chunkv = _mm_srli_epi32::<{ crate::entries::CHUNK_SHIFT as i32 }>(jv);
            let offv = _mm_i32gather_epi32::<4>(rows.entry_off.as_ptr() as *const i32, chunkv);
            let ppv = _mm_add_epi32(ppv, offv);
            (qv, iv, jv, hv, ppv)
        };
        let (ia, ib) = (index(0), index(1));
        let ppv = [ia.4, ib.4];
        // (the radii are the particles')
        let mb = rows.meff.as_ptr();
        let rb = p.radius.as_ptr();
        let meff: P = [
            _mm256_i32gather_pd::<8>(mb, ia.0),
            _mm256_i32gather_pd::<8>(mb, ib.0),
        ];
        let radi: P = [
            _mm256_i32gather_pd::<8>(rb, ia.1),
            _mm256_i32gather_pd::<8>(rb, ib.1),
        ];
        let radj: P = [
            _mm256_i32gather_pd::<8>(rb, ia.2),
            _mm256_i32gather_pd::<8>(rb, ib.2),
        ];
        let vec3 = |base: *const Vec3, a: __m128i, b: __m128i| -> [P; 3] {
            let f = base as *const f64;
            let (a, b) = (three(a), three(b));
            std::array::from_fn(|k| {
                [
                    _mm256_i32gather_pd::<8>(f.add(k), a),
                    _mm256_i32gather_pd::<8>(f.add(k), b),
                ]
            })
        };
        // the lanes' velocities and angular velocities: each slot's three doubles and the
        // next one's first loaded whole and the four lanes transposed (the fourth row
        // unused), where no lane is the last slot (whose load would pass the array's
        // end), else gathered
        let slots = |g: usize, own: bool| -> [usize; 4] {
            let mg = m[g];
            std::array::from_fn(|l| {
                if own {
                    first + *t.k.get_unchecked(mg + l) as usize
                } else {
                    *t.j.get_unchecked(mg + l) as usize
                }
            })
        };
        let (sa, sb, ja, jb) = (slots(0, true), slots(1, true), slots(0, false), slots(1, false));
        let last = p.v.len().min(p.omega.len()) - 1;
        let whole = [sa, sb, ja, jb].iter().all(|s| s.iter().all(|&k| k < last));
        let rows4 = |base: *const Vec3, s: [usize; 4]| -> [__m256d; 4] {
            let ld = |l: usize| _mm256_loadu_pd(base.add(s[l]) as *const f64);
            crate::simd::transpose4([ld(0), ld(1), ld(2), ld(3)])
        };
        let pair3 = |base: *const Vec3, a: [usize; 4], b: [usize; 4]| -> [P; 3] {
            let (ra, rb) = (rows4(base, a), rows4(base, b));
            std::array::from_fn(|k| [ra[k], rb[k]])
        };
        let (vi, vj, wi, wj) = if whole {
            (
                pair3(p.v.as_ptr(), sa, sb),
                pair3(p.v.as_ptr(), ja, jb),
                pair3(p.omega.as_ptr(), sa, sb),
                pair3(p.omega.as_ptr(), ja, jb),
            )
        } else {
            (
                vec3(p.v.as_ptr(), ia.1, ib.1),
                vec3(p.v.as_ptr(), ia.2, ib.2),
                vec3(p.omega.as_ptr(), ia.1, ib.1),
                vec3(p.omega.as_ptr(), ia.2, ib.2),
            )
        };
        let mut s = vec3(hist.as_ptr(), ia.3, ib.3);
        let load = |v: &[f64]| -> P {
            [
                _mm256_loadu_pd(v.as_ptr().add(m[0])),
                _mm256_loadu_pd(v.as_ptr().add(m[1])),
            ]
        };
        let dx = [load(t.dx), load(t.dy), load(t.dz)];
        let rsq = load(t.rsq);
        let one = two(_mm256_set1_pd(1.0));
        let zero = two(_mm256_setzero_pd());
        let sign = two(_mm256_set1_pd(-0.0));

        // ContactGeometry::pair
        let r = sqrt(rsq);
        let rinv = div(one, r);
        let rsqinv = div(one, rsq);
        let vr = [sub(vi[0], vj[0]), sub(vi[1], vj[1]), sub(vi[2], vj[2])];
        let vnnr = add(add(mul(vr[0], dx[0]), mul(vr[1], dx[1])), mul(vr[2], dx[2]));
        let vn: [P; 3] = std::array::from_fn(|a| mul(mul(dx[a], vnnr), rsqinv));
        let vt: [P; 3] = std::array::from_fn(|a| sub(vr[a], vn[a]));
        let wr: [P; 3] =
            std::array::from_fn(|a| mul(add(mul(radi, wi[a]), mul(radj, wj[a])), rinv));
        let vtr = [
            sub(vt[0], sub(mul(dx[2], wr[1]), mul(dx[1], wr[2]))),
            sub(vt[1], sub(mul(dx[0], wr[2]), mul(dx[2], wr[0]))),
            sub(vt[2], sub(mul(dx[1], wr[0]), mul(dx[0], wr[1]))),
        ];
        let radsum = add(radi, radj);
        let overlap = sub(radsum, r);
        // the Hertz factor, 1 for Hooke
        let polyhertz = blendv(one, sqrt(div(mul(mul(overlap, radi), radj), radsum)), hertz);

        // hertz_history::force (hooke_history::force without the factor)
        let damp = mul(mul(mul(meff, gamma_n), vnnr), rsqinv);
        let mut ccel = sub(mul(mul(kn, overlap), rinv), damp);
        ccel = mul(ccel, polyhertz);
        let clamp = and(limit, lt(ccel, zero));
        ccel = andnot(clamp, ccel);

        // history_contact
        if update {
            let dtv = two(_mm256_set1_pd(dt));
            s = std::array::from_fn(|a| add(s[a], mul(vtr[a], dtv)));
        }
        let shrmag2 = add(add(mul(s[0], s[0]), mul(s[1], s[1])), mul(s[2], s[2]));
        let rsht = mul(
            add(add(mul(s[0], dx[0]), mul(s[1], dx[1])), mul(s[2], dx[2])),
            rsqinv,
        );
        if update {
            s = std::array::from_fn(|a| sub(s[a], mul(rsht, dx[a])));
        }
        let mgt = mul(meff, gamma_t);
        let neg_polyhertz = xor(polyhertz, sign);
        let mut fs: [P; 3] =
            std::array::from_fn(|a| mul(neg_polyhertz, add(mul(kt, s[a]), mul(mgt, vtr[a]))));
        let fsmag2 = add(add(mul(fs[0], fs[0]), mul(fs[1], fs[1])), mul(fs[2], fs[2]));
        let fn_ = mul(mu, andnot(sign, mul(ccel, r)));
        let fsmag = sqrt(fsmag2);
        let sliding = gt(fsmag, fn_);
        let nonzero = neq(shrmag2, zero);
        let rescale = and(sliding, nonzero);
        let cancel = andnot(nonzero, sliding);
        let ratio = div(fn_, fsmag);
        for a in 0..3 {
            let c = div(mul(mgt, vtr[a]), kt);
            s[a] = blendv(s[a], sub(mul(ratio, add(s[a], c)), c), rescale);
            fs[a] = andnot(cancel, blendv(fs[a], mul(fs[a], ratio), rescale));
        }
        let f: [P; 3] = std::array::from_fn(|a| add(mul(dx[a], ccel), fs[a]));
        let tor = [
            mul(rinv, sub(mul(dx[1], fs[2]), mul(dx[2], fs[1]))),
            mul(rinv, sub(mul(dx[2], fs[0]), mul(dx[0], fs[2]))),
            mul(rinv, sub(mul(dx[0], fs[1]), mul(dx[1], fs[0]))),
        ];
        let rt: [P; 3] = std::array::from_fn(|a| mul(radi, tor[a]));
        // (spelt out: a closure over the group here was left uninlined, its copies in memory)
        macro_rules! group {
            ($g:expr) => {
                Group {
                    f: [f[0][$g], f[1][$g], f[2][$g]],
                    tor: [tor[0][$g], tor[1][$g], tor[2][$g]],
                    rt: [rt[0][$g], rt[1][$g], rt[2][$g]],
                    s: [s[0][$g], s[1][$g], s[2][$g]],
                    overlap: overlap[$g],
                    radi: radi[$g],
                    radj: radj[$g],
                    ppv: ppv[$g],
                }
            };
        }
        [group!(0), group!(1)]
    }
}

simd_fn! {
    /// The scatter of a group computed by [`contact_compute2_avx2`] for the touching pairs
    /// `m..m + 4`: force entries, histories, owner sums (lane by lane in row order) and the
    /// overlap check.
    ///
    /// # Safety
    /// As [`contact_compute2_avx2`].
    #[inline]
    unsafe fn contact_scatter_avx2(c: &Chunk, t: &Touching<'_>, m: usize, g: &Group, out: &mut Sums) {
        let Chunk { p, rows, first, .. } = *c;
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
        let Group {
            f,
            tor,
            rt,
            s,
            overlap,
            radi,
            radj,
            ppv,
        } = *g;
        let zero = _mm256_setzero_pd();
        let p0 = rows.pair_start[first] as usize;
        let (tq, tk) = (t.q.get_unchecked(m..m + 4), t.k.get_unchecked(m..m + 4));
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
