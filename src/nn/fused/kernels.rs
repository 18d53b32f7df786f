//! The row kernels behind the fused bias + LayerNorm + tanh op, on plain `f32` slices.
//!
//! Layout: `rows` rows of `width` values, row-major. Per row, with `v = z + bias`:
//! `mean = sum(v) / n`, `var = sum((v - mean)^2) / n` (biased, as LayerNorm uses),
//! `rstd = 1 / sqrt(var + epsilon)`, `xhat = (v - mean) rstd`, `y = tanh(gamma xhat + beta)`.
//!
//! The backward pass, given `dy` (the loss gradient at y):
//! `dt = dy (1 - y^2)`, `dgamma = sum_rows(dt xhat)`, `dbeta = sum_rows(dt)`,
//! `dxhat = dt gamma`, `dz = rstd (dxhat - mean(dxhat) - xhat mean(dxhat xhat))` per row, and
//! `dbias = sum_rows(dz)`.
//!
//! Every loop is written so that LLVM vectorises it (fixed 8-lane partial sums for reductions,
//! a branch-free rational tanh); on x86-64 the entry points run an AVX2 + FMA copy when the CPU
//! has it. Results differ from the unfused ops only by float rounding (tested below).

/// Lanes of the partial sums: one AVX register of f32.
const LANES: usize = 8;

/// `a b + c`: one fused multiply-add in the FMA builds (where `mul_add` is an instruction),
/// a multiply and an add elsewhere (where it would be a libm call).
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// tanh as Eigen's rational approximation (odd polynomial of degree 13 over even of degree 6,
/// input clamped to +-7.9053, where tanh is 1 to f32 precision). Max error against f64 tanh is a
/// few ulp (tested). Branch-free, so it vectorises where the libm call does not.
#[inline(always)]
fn tanh_with<const FMA: bool>(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const ALPHA: [f32; 7] = [
        4.893_524_6e-3,
        6.372_619_3e-4,
        1.485_722_4e-5,
        5.122_297e-8,
        -8.604_672e-11,
        2.000_188e-13,
        -2.760_768_5e-16,
    ];
    const BETA: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347e-4, 1.198_258_4e-6];
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = ALPHA[6];
    for &a in ALPHA[..6].iter().rev() {
        p = madd::<FMA>(p, x2, a);
    }
    let q = madd::<FMA>(madd::<FMA>(madd::<FMA>(BETA[3], x2, BETA[2]), x2, BETA[1]), x2, BETA[0]);
    x * p / q
}

#[inline(always)]
fn sum(values: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let chunks = values.chunks_exact(LANES);
    let tail: f32 = chunks.remainder().iter().sum();
    for chunk in chunks {
        for k in 0..LANES {
            acc[k] += chunk[k];
        }
    }
    acc.iter().sum::<f32>() + tail
}

#[inline(always)]
fn sum_product(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let a_chunks = a.chunks_exact(LANES);
    let b_chunks = b.chunks_exact(LANES);
    let tail: f32 = a_chunks.remainder().iter().zip(b_chunks.remainder()).map(|(x, y)| x * y).sum();
    for (ca, cb) in a_chunks.zip(b_chunks) {
        for k in 0..LANES {
            acc[k] += ca[k] * cb[k];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// The affine parameters of one layer, each `width` long.
#[derive(Clone, Copy)]
pub struct Affine<'a> {
    pub bias: &'a [f32],
    pub gamma: &'a [f32],
    pub beta: &'a [f32],
    pub epsilon: f32,
}

/// One row forward, in place: `z` (the row of x W) becomes y; writes xhat and returns rstd when
/// `xhat` is given (training).
#[inline(always)]
fn forward_row<const FMA: bool>(z: &mut [f32], p: Affine, xhat: Option<&mut [f32]>) -> f32 {
    let n = z.len() as f32;
    for (v, b) in z.iter_mut().zip(p.bias) {
        *v += b;
    }
    let mean = sum(z) / n;
    for v in z.iter_mut() {
        *v -= mean;
    }
    let var = sum_product(z, z) / n;
    let rstd = 1.0 / (var + p.epsilon).sqrt();
    match xhat {
        Some(xhat) => {
            for (((v, h), g), b) in z.iter_mut().zip(xhat.iter_mut()).zip(p.gamma).zip(p.beta) {
                *h = *v * rstd;
                *v = tanh_with::<FMA>(madd::<FMA>(*h, *g, *b));
            }
        }
        None => {
            for ((v, g), b) in z.iter_mut().zip(p.gamma).zip(p.beta) {
                *v = tanh_with::<FMA>(madd::<FMA>(*v * rstd, *g, *b));
            }
        }
    }
    rstd
}

#[inline(always)]
fn forward_generic<const FMA: bool>(
    z: &mut [f32],
    width: usize,
    p: Affine,
    mut saved: Option<(&mut [f32], &mut [f32])>,
) {
    for (r, row) in z.chunks_exact_mut(width).enumerate() {
        match saved.as_mut() {
            Some((xhat, rstd)) => {
                rstd[r] = forward_row::<FMA>(row, p, Some(&mut xhat[r * width..(r + 1) * width]))
            }
            None => {
                forward_row::<FMA>(row, p, None);
            }
        }
    }
}

/// The sums over rows that the parameters' gradients need, each `width` long.
pub struct ParamGrads {
    pub bias: Vec<f32>,
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
}

#[inline(always)]
fn backward_generic(
    dy: &mut [f32],
    y: &[f32],
    xhat: &[f32],
    rstd: &[f32],
    gamma: &[f32],
    grads: &mut ParamGrads,
) {
    let width = gamma.len();
    let n = width as f32;
    for (r, d) in dy.chunks_exact_mut(width).enumerate() {
        let y = &y[r * width..(r + 1) * width];
        let h = &xhat[r * width..(r + 1) * width];
        // d <- dt = dy (1 - y^2); accumulate dgamma, dbeta; then d <- dxhat = dt gamma.
        for ((((d, y), h), g), (dg, db)) in d
            .iter_mut()
            .zip(y)
            .zip(h)
            .zip(gamma)
            .zip(grads.gamma.iter_mut().zip(grads.beta.iter_mut()))
        {
            let dt = *d * (1.0 - y * y);
            *dg += dt * h;
            *db += dt;
            *d = dt * g;
        }
        let mean_dxhat = sum(d) / n;
        let mean_dxhat_xhat = sum_product(d, h) / n;
        let s = rstd[r];
        for ((d, h), dbias) in d.iter_mut().zip(h).zip(grads.bias.iter_mut()) {
            *d = s * (*d - mean_dxhat - h * mean_dxhat_xhat);
            *dbias += *d;
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn has_avx2_fma() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn forward_avx2(z: &mut [f32], width: usize, p: Affine, saved: Option<(&mut [f32], &mut [f32])>) {
    forward_generic::<true>(z, width, p, saved)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn backward_avx2(
    dy: &mut [f32],
    y: &[f32],
    xhat: &[f32],
    rstd: &[f32],
    gamma: &[f32],
    grads: &mut ParamGrads,
) {
    backward_generic(dy, y, xhat, rstd, gamma, grads)
}

/// Forward over all rows: `z` ([rows, width], the rows of x W) becomes y in place. With `saved`
/// = (xhat [rows, width], rstd [rows]), also stores what the backward pass needs.
pub fn forward(z: &mut [f32], p: Affine, saved: Option<(&mut [f32], &mut [f32])>) {
    let width = p.gamma.len();
    assert!(
        width > 0 && z.len().is_multiple_of(width),
        "fused layer: {} values are not rows of {width}",
        z.len()
    );
    assert!(
        p.bias.len() == width && p.beta.len() == width,
        "fused layer: parameter widths differ from {width}"
    );
    if let Some((xhat, rstd)) = &saved {
        assert!(
            xhat.len() == z.len() && rstd.len() * width == z.len(),
            "fused layer: saved buffers mis-sized"
        );
    }
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        return unsafe { forward_avx2(z, width, p, saved) };
    }
    forward_generic::<false>(z, width, p, saved)
}

/// Backward over all rows: `dy` ([rows, width]) becomes dz in place; returns the parameter
/// gradients (sums over rows).
pub fn backward(
    dy: &mut [f32],
    y: &[f32],
    xhat: &[f32],
    rstd: &[f32],
    gamma: &[f32],
) -> ParamGrads {
    let width = gamma.len();
    assert!(
        width > 0 && dy.len().is_multiple_of(width),
        "fused layer: {} gradients are not rows of {width}",
        dy.len()
    );
    assert!(
        y.len() == dy.len() && xhat.len() == dy.len() && rstd.len() * width == dy.len(),
        "fused layer: saved buffers mis-sized"
    );
    let mut grads =
        ParamGrads { bias: vec![0.0; width], gamma: vec![0.0; width], beta: vec![0.0; width] };
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        unsafe { backward_avx2(dy, y, xhat, rstd, gamma, &mut grads) };
        return grads;
    }
    backward_generic(dy, y, xhat, rstd, gamma, &mut grads);
    grads
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The largest |tanh_with - f64 tanh| on [-12, 12] in steps of 1e-3.
    fn worst_tanh_error<const FMA: bool>() -> f64 {
        let mut worst = 0.0f64;
        let mut x = -12.0f32;
        while x <= 12.0 {
            worst = worst.max((tanh_with::<FMA>(x) as f64 - (x as f64).tanh()).abs());
            x += 1e-3;
        }
        worst
    }

    #[test]
    fn tanh_matches_f64_tanh_to_a_few_ulp() {
        let worst = worst_tanh_error::<false>();
        assert!(worst < 4e-7, "max |tanh error| {worst}");
        assert_eq!(tanh_with::<false>(0.0), 0.0);
        assert_eq!(tanh_with::<false>(1e4), 1.0);
        assert_eq!(tanh_with::<false>(-1e4), -1.0);
        // Odd: tanh(-x) = -tanh(x) exactly.
        assert_eq!(tanh_with::<false>(-0.3), -tanh_with::<false>(0.3));
    }

    /// The FMA build's tanh (the one the AVX2 kernels run) is as accurate.
    #[test]
    fn fma_tanh_matches_f64_tanh_to_a_few_ulp() {
        let worst = worst_tanh_error::<true>();
        assert!(worst < 4e-7, "max |tanh error| {worst}");
    }

    #[test]
    fn tanh_is_nan_on_nan() {
        assert!(tanh_with::<false>(f32::NAN).is_nan() && tanh_with::<true>(f32::NAN).is_nan());
    }

    /// One row [1, 2, 3] with bias [0, 0, 1] -> v = [1, 2, 4]: mean 7/3, centred [-4/3, -1/3, 5/3],
    /// var (16 + 1 + 25) / 27 = 14/9, rstd = 3 / sqrt(14) (epsilon 0), xhat = [-4, -1, 5] / sqrt(14).
    /// gamma [1, 2, 1], beta [0, 0, 0.5]: y = tanh([-1.069045, -0.534522, 1.836306]).
    #[test]
    fn forward_by_hand() {
        let mut z = vec![1.0, 2.0, 3.0];
        let mut xhat = vec![0.0; 3];
        let mut rstd = vec![0.0; 1];
        let p = Affine {
            bias: &[0.0, 0.0, 1.0],
            gamma: &[1.0, 2.0, 1.0],
            beta: &[0.0, 0.0, 0.5],
            epsilon: 0.0,
        };
        forward(&mut z, p, Some((&mut xhat, &mut rstd)));
        let s14 = 14f64.sqrt();
        let expected_xhat = [-4.0 / s14, -1.0 / s14, 5.0 / s14];
        let expected_y = [
            expected_xhat[0].tanh(),
            (2.0 * expected_xhat[1]).tanh(),
            (expected_xhat[2] + 0.5).tanh(),
        ];
        for i in 0..3 {
            assert!((xhat[i] as f64 - expected_xhat[i]).abs() < 1e-6, "xhat {xhat:?}");
            assert!((z[i] as f64 - expected_y[i]).abs() < 1e-6, "y {z:?}");
        }
        assert!((rstd[0] as f64 - 3.0 / s14).abs() < 1e-6);
        // Inference (no saved buffers) computes the same y.
        let mut z2 = vec![1.0, 2.0, 3.0];
        forward(&mut z2, p, None);
        assert_eq!(z2, z);
    }

    /// Backward of the row above against central finite differences of the f64 forward, for
    /// the loss sum(c * y) with c = [0.3, -1.2, 0.7].
    #[test]
    fn backward_matches_finite_differences() {
        let z = [1.0f64, 2.0, 3.0, -0.5, 0.25, 4.0];
        let bias = [0.1f64, -0.2, 0.3];
        let gamma = [1.0f64, 2.0, 0.5];
        let beta = [0.0f64, 0.1, -0.3];
        let c = [0.3f64, -1.2, 0.7, 1.1, 0.4, -0.9];
        let eps = 1e-5;
        let loss = |z: &[f64], bias: &[f64], gamma: &[f64], beta: &[f64]| -> f64 {
            let mut total = 0.0;
            for r in 0..2 {
                let v: Vec<f64> = (0..3).map(|j| z[r * 3 + j] + bias[j]).collect();
                let mean = v.iter().sum::<f64>() / 3.0;
                let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 3.0;
                for j in 0..3 {
                    let h = (v[j] - mean) / (var + eps).sqrt();
                    total += c[r * 3 + j] * (gamma[j] * h + beta[j]).tanh();
                }
            }
            total
        };
        let f = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<f32>>();
        let (bias32, gamma32, beta32) = (f(&bias), f(&gamma), f(&beta));
        let mut y = f(&z);
        let mut xhat = vec![0.0; 6];
        let mut rstd = vec![0.0; 2];
        let p = Affine { bias: &bias32, gamma: &gamma32, beta: &beta32, epsilon: eps as f32 };
        forward(&mut y, p, Some((&mut xhat, &mut rstd)));
        let mut dz = f(&c);
        let grads = backward(&mut dz, &y, &xhat, &rstd, &gamma32);

        let h = 1e-6;
        let numeric = |which: usize, i: usize| {
            let mut args = [z.to_vec(), bias.to_vec(), gamma.to_vec(), beta.to_vec()];
            args[which][i] += h;
            let up = loss(&args[0], &args[1], &args[2], &args[3]);
            args[which][i] -= 2.0 * h;
            let down = loss(&args[0], &args[1], &args[2], &args[3]);
            (up - down) / (2.0 * h)
        };
        assert_eq!(dz.len(), 6);
        for (i, &d) in dz.iter().enumerate() {
            assert!((d as f64 - numeric(0, i)).abs() < 1e-4, "dz[{i}] {d} vs {}", numeric(0, i));
        }
        for (which, got) in [(1, &grads.bias), (2, &grads.gamma), (3, &grads.beta)] {
            assert_eq!(got.len(), 3);
            for (i, &g) in got.iter().enumerate() {
                assert!(
                    (g as f64 - numeric(which, i)).abs() < 1e-4,
                    "param {which}[{i}] {g} vs {}",
                    numeric(which, i)
                );
            }
        }
    }

    #[test]
    fn wide_rows_use_the_lane_sums_and_the_tail() {
        // 19 = 2 full lanes of 8 + a tail of 3: mean and variance must count every value.
        let width = 19;
        let mut z: Vec<f32> = (0..width).map(|i| i as f32).collect();
        let ones = vec![1.0; width];
        let zeros = vec![0.0; width];
        let mut xhat = vec![0.0; width];
        let mut rstd = vec![0.0; 1];
        let p = Affine { bias: &zeros, gamma: &ones, beta: &zeros, epsilon: 0.0 };
        forward(&mut z, p, Some((&mut xhat, &mut rstd)));
        // Values 0..18: mean 9, var (n^2 - 1) / 12 = 30.
        assert!((rstd[0] - 1.0 / 30f32.sqrt()).abs() < 1e-6);
        assert!(xhat.iter().sum::<f32>().abs() < 1e-5);
        assert!((xhat[0] + 9.0 / 30f32.sqrt()).abs() < 1e-5);
    }
}
