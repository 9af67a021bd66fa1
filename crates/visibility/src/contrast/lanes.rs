//! The descriptor's row sums in f32 lanes, each in two versions that give identical results:
//! portable code, and explicit AVX2 registers (the compiler's own vectorisation of lane
//! arrays splits them into pieces of two, one and four lanes and runs no faster than scalar
//! code). Lane k of [`weighted_energy_sums`] adds the pixels x ≡ k + 1 (mod [`LANES`]) with
//! the same f32 multiplications and additions in the same order (no fused multiply-add), and
//! the lanes are added up last in f64 in lane order; [`tile_sums`] adds a tile's 16 values by
//! the same halving tree in both.
//!
//! `AVX = true` is only instantiated inside functions compiled with AVX2 enabled, after the
//! CPU was found to have it ([`super::row_pass`]).

/// Lanes of [`weighted_energy_sums`]: two AVX2 registers per sum, so that two additions are
/// in flight at once (one accumulator would wait on each addition's latency).
const LANES: usize = 16;

/// Pixels of a noise tile's row segment.
pub(super) const TILE: usize = 16;

/// The whole arrays of `N` values of a slice, in order (its last `len % N` values left out).
#[inline(always)]
pub(super) fn arrays<T, const N: usize>(values: &[T]) -> impl Iterator<Item = &[T; N]> {
    values
        .chunks_exact(N)
        .map(|chunk| chunk.try_into().expect("chunks_exact gives N values"))
}

/// The Sobel gradient energy (÷ 8 per component) of a row from the rows above and below it,
/// into `out` (0 at the row's two ends).
#[inline(always)]
pub(super) fn row_energy(up: &[f32], row: &[f32], down: &[f32], out: &mut [f32]) {
    let n = row.len();
    out[0] = 0.0;
    out[n - 1] = 0.0;
    // Shifted views of equal length, so that the loop has no bounds checks and vectorises.
    let m = n - 2;
    let (u0, u1, u2) = (&up[..m], &up[1..m + 1], &up[2..]);
    let (r0, r2) = (&row[..m], &row[2..]);
    let (d0, d1, d2) = (&down[..m], &down[1..m + 1], &down[2..]);
    let out = &mut out[1..m + 1];
    for k in 0..m {
        let gx = (u2[k] + 2.0 * r2[k] + d2[k]) - (u0[k] + 2.0 * r0[k] + d0[k]);
        let gy = (d0[k] + 2.0 * d1[k] + d2[k]) - (u0[k] + 2.0 * u1[k] + u2[k]);
        out[k] = (gx * gx + gy * gy) * (1.0 / 64.0);
    }
}

/// Σ k·e and Σ k·v over the interior of a row (its two end pixels carry no weight:
/// [`super::Weights`] are 0 on the image border), k the stored weights (whole numbers, exact
/// in f32), e the [`row_energy`] and v the row's values; a row of a few thousand pixels keeps
/// f32's relative error near 10⁻⁶. The portable version computes the energy into `scratch`
/// first; the AVX2 version computes it in registers, pixel for pixel the same, and never
/// stores it.
#[inline(always)]
pub(super) fn weighted_energy_sums<const AVX: bool>(
    up: &[f32],
    row: &[f32],
    down: &[f32],
    weight: &[u16],
    scratch: &mut [f32],
) -> [f64; 2] {
    let n = row.len();
    let whole = (n - 2) - (n - 2) % LANES;
    let mut lanes = [[0.0f32; LANES]; 2];
    #[cfg(target_arch = "x86_64")]
    if AVX {
        // SAFETY: `AVX` is true only where the CPU has AVX2 (module documentation).
        lanes = unsafe { weighted_energy_lanes_avx2(up, row, down, &weight[1..whole + 1]) };
    }
    if !AVX {
        row_energy(up, row, down, scratch);
        let w16 = arrays::<_, LANES>(&weight[1..whole + 1]);
        let e16 = arrays::<_, LANES>(&scratch[1..whole + 1]);
        let v16 = arrays::<_, LANES>(&row[1..whole + 1]);
        for ((w, e), v) in w16.zip(e16).zip(v16) {
            for k in 0..LANES {
                let w = f32::from(w[k]);
                lanes[0][k] += w * e[k];
                lanes[1][k] += w * v[k];
            }
        }
    }
    let out = lanes.map(|lane| lane.iter().map(|&x| f64::from(x)).sum::<f64>());
    add_tail(
        out,
        [&up[whole..], &row[whole..], &down[whole..]],
        &weight[whole..],
    )
}

/// `sums` plus the terms of [`weighted_energy_sums`] of a row's tail, the pixels after its
/// last whole group of [`LANES`]: the rows and weights from that group's end (x = whole) on,
/// fewer than [`LANES`] + 2 values, their energies as [`row_energy`] computes them.
fn add_tail(mut sums: [f64; 2], rows: [&[f32]; 3], weight: &[u16]) -> [f64; 2] {
    let [up, row, down] = rows;
    let mut energy = [0.0f32; LANES + 2];
    let energy = &mut energy[..row.len()];
    row_energy(up, row, down, energy);
    let inner = 1..row.len() - 1;
    for ((&k, &e), &v) in weight[inner.clone()]
        .iter()
        .zip(&energy[inner.clone()])
        .zip(&row[inner])
    {
        let w = f32::from(k);
        sums[0] += f64::from(w * e);
        sums[1] += f64::from(w * v);
    }
    sums
}

/// The lanes of [`weighted_energy_sums`] in AVX2 registers, for the `weight.len()` (a multiple
/// of [`LANES`]) pixels from x = 1 on.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn weighted_energy_lanes_avx2(
    up: &[f32],
    row: &[f32],
    down: &[f32],
    weight: &[u16],
) -> [[f32; LANES]; 2] {
    use std::arch::x86_64::*;
    let n = weight.len();
    assert!(n % LANES == 0 && up.len() >= n + 2 && row.len() >= n + 2 && down.len() >= n + 2);
    let (two, sixty_fourth) = (_mm256_set1_ps(2.0), _mm256_set1_ps(1.0 / 64.0));
    let mut acc = [[_mm256_setzero_ps(); 2]; 2];
    for i in (0..n).step_by(LANES) {
        for (half, at) in [i, i + 8].into_iter().enumerate() {
            // SAFETY: at + 2 + 8 ≤ n + 2, within the three rows, and at + 8 ≤ n (asserted).
            let load = |v: &[f32], k: usize| unsafe { _mm256_loadu_ps(v.as_ptr().add(k)) };
            let (u0, u1, u2) = (load(up, at), load(up, at + 1), load(up, at + 2));
            let (r0, r1, r2) = (load(row, at), load(row, at + 1), load(row, at + 2));
            let (d0, d1, d2) = (load(down, at), load(down, at + 1), load(down, at + 2));
            let side = |a, b, c| _mm256_add_ps(_mm256_add_ps(a, _mm256_mul_ps(two, b)), c);
            let gx = _mm256_sub_ps(side(u2, r2, d2), side(u0, r0, d0));
            let gy = _mm256_sub_ps(side(d0, d1, d2), side(u0, u1, u2));
            let e = _mm256_mul_ps(
                _mm256_add_ps(_mm256_mul_ps(gx, gx), _mm256_mul_ps(gy, gy)),
                sixty_fourth,
            );
            // SAFETY: at + 8 ≤ n weights.
            let packed = unsafe { _mm_loadu_si128(weight.as_ptr().add(at).cast()) };
            let w = _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(packed));
            acc[0][half] = _mm256_add_ps(acc[0][half], _mm256_mul_ps(w, e));
            acc[1][half] = _mm256_add_ps(acc[1][half], _mm256_mul_ps(w, r1));
        }
    }
    let mut out = [[0.0f32; LANES]; 2];
    for (o, a) in out.iter_mut().zip(&acc) {
        // SAFETY: each store writes 8 of the 16 lanes.
        unsafe {
            _mm256_storeu_ps(o.as_mut_ptr(), a[0]);
            _mm256_storeu_ps(o.as_mut_ptr().add(8), a[1]);
        }
    }
    out
}

/// [`weighted_energy_sums`] of 8-bit rows whose row values are their levels (γ = 1), in
/// AVX2's 16-bit integer lanes, straight from the decoded bytes: the Sobel sums are exact in
/// 16 bits (at most 4 · 255) and gx² + gy² in 32 (`vpmaddwd`), so the energies are those of
/// the f32 rows to the bit, and so are the sums (the same products added to the same lanes in
/// the same order, the tail by [`add_tail`]); about half the instructions, and
/// no f32 copy of the rows.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) unsafe fn weighted_energy_sums_u8(rows: [&[u8]; 3], weight: &[u16]) -> [f64; 2] {
    let n = rows[1].len();
    let whole = (n - 2) - (n - 2) % LANES;
    // SAFETY: the caller's CPU has AVX2.
    let lanes = unsafe { weighted_energy_lanes_u8_avx2(rows, &weight[1..whole + 1]) };
    let out = lanes.map(|lane| lane.iter().map(|&x| f64::from(x)).sum::<f64>());
    // The tail's few levels as f32 values, for `add_tail`.
    let tail = n - whole;
    let mut values = [[0.0f32; LANES + 2]; 3];
    for (v, r) in values.iter_mut().zip(rows) {
        for (v, &level) in v.iter_mut().zip(&r[whole..]) {
            *v = f32::from(level);
        }
    }
    add_tail(out, values.each_ref().map(|v| &v[..tail]), &weight[whole..])
}

/// The lanes of [`weighted_energy_sums_u8`] in AVX2 registers, for the `weight.len()` (a
/// multiple of [`LANES`]) pixels from x = 1 on, in the lane order of
/// [`weighted_energy_lanes_avx2`] (lane k: the pixels x ≡ k + 1 mod 16).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn weighted_energy_lanes_u8_avx2(rows: [&[u8]; 3], weight: &[u16]) -> [[f32; LANES]; 2] {
    use std::arch::x86_64::*;
    let n = weight.len();
    let [up, row, down] = rows;
    assert!(n % LANES == 0 && up.len() >= n + 2 && row.len() >= n + 2 && down.len() >= n + 2);
    let sixty_fourth = _mm256_set1_ps(1.0 / 64.0);
    let zero = _mm256_setzero_si256();
    // Unpacking interleaves within 128-bit halves: the low unpack holds pixels 0–3 and 8–11 of
    // each 16, the high one 4–7 and 12–15.
    let (mut e_lo, mut e_hi, mut v_lo, mut v_hi) = (
        _mm256_setzero_ps(),
        _mm256_setzero_ps(),
        _mm256_setzero_ps(),
        _mm256_setzero_ps(),
    );
    for at in (0..n).step_by(LANES) {
        // SAFETY: at + 2 + 16 ≤ n + 2 bytes of each row, and at + 16 ≤ n weights (asserted).
        let load = |v: &[u8], k: usize| unsafe {
            _mm256_cvtepu8_epi16(_mm_loadu_si128(v.as_ptr().add(k).cast()))
        };
        let (u0, u1, u2) = (load(up, at), load(up, at + 1), load(up, at + 2));
        let (r0, r1, r2) = (load(row, at), load(row, at + 1), load(row, at + 2));
        let (d0, d1, d2) = (load(down, at), load(down, at + 1), load(down, at + 2));
        let side = |a, b, c| _mm256_add_epi16(_mm256_add_epi16(a, _mm256_slli_epi16::<1>(b)), c);
        let gx = _mm256_sub_epi16(side(u2, r2, d2), side(u0, r0, d0));
        let gy = _mm256_sub_epi16(side(d0, d1, d2), side(u0, u1, u2));
        let energy = |pairs| {
            _mm256_mul_ps(
                _mm256_cvtepi32_ps(_mm256_madd_epi16(pairs, pairs)),
                sixty_fourth,
            )
        };
        let (lo, hi) = (
            energy(_mm256_unpacklo_epi16(gx, gy)),
            energy(_mm256_unpackhi_epi16(gx, gy)),
        );
        // SAFETY: at + 16 ≤ n weights.
        let w = unsafe { _mm256_loadu_si256(weight.as_ptr().add(at).cast()) };
        let w_lo = _mm256_cvtepi32_ps(_mm256_unpacklo_epi16(w, zero));
        let w_hi = _mm256_cvtepi32_ps(_mm256_unpackhi_epi16(w, zero));
        let r_lo = _mm256_cvtepi32_ps(_mm256_unpacklo_epi16(r1, zero));
        let r_hi = _mm256_cvtepi32_ps(_mm256_unpackhi_epi16(r1, zero));
        e_lo = _mm256_add_ps(e_lo, _mm256_mul_ps(w_lo, lo));
        e_hi = _mm256_add_ps(e_hi, _mm256_mul_ps(w_hi, hi));
        v_lo = _mm256_add_ps(v_lo, _mm256_mul_ps(w_lo, r_lo));
        v_hi = _mm256_add_ps(v_hi, _mm256_mul_ps(w_hi, r_hi));
    }
    let unpermute = |lo: __m256, hi: __m256| {
        let (mut a, mut b) = ([0.0f32; 8], [0.0f32; 8]);
        // SAFETY: each store writes 8 lanes.
        unsafe {
            _mm256_storeu_ps(a.as_mut_ptr(), lo);
            _mm256_storeu_ps(b.as_mut_ptr(), hi);
        }
        let mut out = [0.0f32; LANES];
        out[..4].copy_from_slice(&a[..4]);
        out[4..8].copy_from_slice(&b[..4]);
        out[8..12].copy_from_slice(&a[4..]);
        out[12..].copy_from_slice(&b[4..]);
        out
    };
    [unpermute(e_lo, e_hi), unpermute(v_lo, v_hi)]
}

/// Σ e·m and Σ m over a tile's row segment of [`TILE`] pixels, each by a halving tree (lane k
/// plus lane k + 8, then k + 4, then k + 2, then k + 1).
#[inline(always)]
pub(super) fn tile_sums<const AVX: bool>(e: &[f32; TILE], m: &[f32; TILE]) -> (f32, f32) {
    #[cfg(target_arch = "x86_64")]
    if AVX {
        // SAFETY: `AVX` is true only where the CPU has AVX2 (module documentation).
        return unsafe { tile_sums_avx2(e, m) };
    }
    let products: [f32; TILE] = std::array::from_fn(|k| e[k] * m[k]);
    (halving_sum(&products), halving_sum(m))
}

fn halving_sum(v: &[f32; TILE]) -> f32 {
    let half: [f32; 8] = std::array::from_fn(|k| v[k] + v[k + 8]);
    let quarter: [f32; 4] = std::array::from_fn(|k| half[k] + half[k + 4]);
    let eighth = [quarter[0] + quarter[2], quarter[1] + quarter[3]];
    eighth[0] + eighth[1]
}

/// [`tile_sums`] in AVX2 registers.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn tile_sums_avx2(e: &[f32; TILE], m: &[f32; TILE]) -> (f32, f32) {
    use std::arch::x86_64::*;
    // SAFETY: both arrays hold 16 values, two loads of 8 each.
    let (e0, e1, m0, m1) = unsafe {
        (
            _mm256_loadu_ps(e.as_ptr()),
            _mm256_loadu_ps(e.as_ptr().add(8)),
            _mm256_loadu_ps(m.as_ptr()),
            _mm256_loadu_ps(m.as_ptr().add(8)),
        )
    };
    let tree = |v: __m256| {
        let quarter = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let eighth = _mm_add_ps(quarter, _mm_movehl_ps(quarter, quarter));
        _mm_cvtss_f32(_mm_add_ss(eighth, _mm_movehdup_ps(eighth)))
    };
    let products = _mm256_add_ps(_mm256_mul_ps(e0, m0), _mm256_mul_ps(e1, m1));
    (tree(products), tree(_mm256_add_ps(m0, m1)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as u32).wrapping_mul(2_654_435_761) ^ seed) as f32 / u32::MAX as f32)
            .collect()
    }

    #[test]
    fn avx2_and_portable_sums_are_identical_and_accurate() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("skipped: this CPU has no AVX2");
            return;
        }
        for n in [3, 18, 37, 1918, 1920] {
            let (up, mid, down) = (row(n, 5), row(n, 6), row(n, 7));
            let weight: Vec<u16> = row(n, 8).iter().map(|&v| (v * 65535.0) as u16).collect();
            let mut scratch = vec![0.0; n];
            let portable = weighted_energy_sums::<false>(&up, &mid, &down, &weight, &mut scratch);
            let avx = weighted_energy_sums::<true>(&up, &mid, &down, &weight, &mut scratch);
            assert_eq!(portable, avx, "{n} pixels");
            // Against the same sums in f64.
            let mut energy = vec![0.0; n];
            row_energy(&up, &mid, &down, &mut energy);
            let exact: f64 = (1..n - 1)
                .map(|x| f64::from(weight[x]) * f64::from(energy[x]))
                .sum();
            assert!(
                (portable[0] - exact).abs() <= 1e-5 * exact,
                "{n}: {portable:?} {exact}"
            );
        }
        // 8-bit rows: the integer kernel gives the f32 rows' sums to the bit.
        for n in [3, 18, 37, 1918, 1920] {
            let bytes: Vec<Vec<u8>> = (0..3)
                .map(|r| row(n, 10 + r).iter().map(|&v| (v * 255.0) as u8).collect())
                .collect();
            let floats: Vec<Vec<f32>> = bytes
                .iter()
                .map(|b| b.iter().map(|&v| f32::from(v)).collect())
                .collect();
            let weight: Vec<u16> = row(n, 9).iter().map(|&v| (v * 65535.0) as u16).collect();
            let mut scratch = vec![0.0; n];
            let f32_rows = [&floats[0][..], &floats[1][..], &floats[2][..]];
            let reference = weighted_energy_sums::<false>(
                f32_rows[0],
                f32_rows[1],
                f32_rows[2],
                &weight,
                &mut scratch,
            );
            // SAFETY: this CPU has AVX2, checked above.
            let integer = unsafe {
                weighted_energy_sums_u8([&bytes[0][..], &bytes[1][..], &bytes[2][..]], &weight)
            };
            assert_eq!(reference, integer, "{n} pixels");
        }
        let e: [f32; TILE] = row(TILE, 4).try_into().unwrap();
        let m: [f32; TILE] = std::array::from_fn(|k| (k % 3 != 0) as u8 as f32);
        assert_eq!(tile_sums::<false>(&e, &m), tile_sums::<true>(&e, &m));
    }
}
