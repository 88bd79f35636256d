//! Kernel self-test: every kernel, forward and backward, on a device, against
//! the CPU reference evaluated in f64, over a table of shapes that includes
//! awkward sizes (1, 3, 17, 65, 243), tiles that do not divide, dispatches past
//! 65535 workgroups and fully masked attention rows. Used by `sta-tfm selftest`
//! and by the test suite, so the two never drift.

use crate::error::Result;
use crate::ops::attention::Geometry as AttnGeometry;
use crate::ops::binary::{self, BinaryOp};
use crate::ops::unary::UnaryOp;
use crate::ops::{adamw, attention, copy, layernorm, loss, matmul, mix2, reduce, unary};
use crate::tensor::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Forward or backward.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Pass {
    Forward,
    Backward,
}

/// `|got - want| <= atol + rtol * |want|`, elementwise.
#[derive(Clone, Copy, Debug)]
pub struct Tolerance {
    pub atol: f64,
    pub rtol: f64,
}

/// One checked case.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CaseResult {
    pub kernel: &'static str,
    pub pass: Pass,
    pub shape: String,
    pub max_abs_err: f64,
    pub max_rel_err: f64,
    pub ok: bool,
    /// The first mismatches (index, got, want, allowed), empty when ok.
    #[serde(skip)]
    pub mismatches: Vec<String>,
}

/// Compare `got` with `want` (llm.c's validate_result): max errors and the first mismatches.
pub fn compare(got: &[f32], want: &[f64], tol: Tolerance) -> (f64, f64, bool, Vec<String>) {
    let (mut max_abs, mut max_rel, mut ok, mut bad) =
        (0.0f64, 0.0f64, got.len() == want.len(), Vec::new());
    if got.len() != want.len() {
        bad.push(format!("length {} != {}", got.len(), want.len()));
    }
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let g = g as f64;
        let err = (g - w).abs();
        let allowed = tol.atol + tol.rtol * w.abs();
        // NaN compares false, so a NaN error fails too.
        let within = err <= allowed;
        if !within {
            ok = false;
            if bad.len() < 5 {
                bad.push(format!(
                    "[{i}] got {g:.8e} want {w:.8e} (|diff| {err:.3e} > {allowed:.3e})"
                ));
            }
        }
        if err.is_finite() {
            max_abs = max_abs.max(err);
            max_rel = max_rel.max(err / w.abs().max(1e-12));
        } else {
            max_abs = f64::INFINITY;
            max_rel = f64::INFINITY;
        }
    }
    (max_abs, max_rel, ok, bad)
}

struct Ctx<'a> {
    dev: &'a Device,
    rng: ChaCha8Rng,
    out: Vec<CaseResult>,
}

impl Ctx<'_> {
    fn rand(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..n).map(|_| self.rng.random_range(lo..hi)).collect()
    }
    fn t(&self, shape: &[usize], d: &[f64]) -> Result<Tensor> {
        Tensor::from_vec(self.dev, shape, d.iter().map(|&v| v as f32).collect())
    }
    fn check(
        &mut self,
        kernel: &'static str,
        pass: Pass,
        shape: String,
        got: &Tensor,
        want: &[f64],
        tol: Tolerance,
    ) -> Result<()> {
        let g = got.to_vec()?;
        let (max_abs_err, max_rel_err, ok, mismatches) = compare(&g, want, tol);
        self.out.push(CaseResult {
            kernel,
            pass,
            shape,
            max_abs_err,
            max_rel_err,
            ok,
            mismatches,
        });
        Ok(())
    }
}

fn r32(v: &[f64]) -> Vec<f64> {
    // Round inputs to f32 so the f64 reference sees exactly what the device sees.
    v.iter().map(|&x| x as f32 as f64).collect()
}

/// Kernel names in the order `run` checks them.
pub const KERNELS: &[&str] = &[
    "matmul",
    "elementwise",
    "gelu",
    "tanh",
    "exp",
    "softmax2",
    "layernorm",
    "attention_view",
    "attention_joint",
    "attention_time",
    "reduce",
    "permute",
    "mpjpe",
    "mpjve",
    "adamw",
    "matmul_f16",
];

/// Run every case of the kernels whose names pass `filter` on `dev`.
///
/// # Errors
/// When the device fails (a wrong value is a failed case, not an error).
pub fn run(dev: &Device, filter: &dyn Fn(&str) -> bool) -> Result<Vec<CaseResult>> {
    let mut c = Ctx {
        dev,
        rng: ChaCha8Rng::seed_from_u64(0x5a7f),
        out: Vec::new(),
    };
    for k in KERNELS {
        if filter(k) {
            match *k {
                "matmul" => matmul_cases(&mut c)?,
                "elementwise" => elementwise_cases(&mut c)?,
                "gelu" => unary_cases(&mut c, "gelu", UnaryOp::Gelu)?,
                "tanh" => unary_cases(&mut c, "tanh", UnaryOp::Tanh)?,
                "exp" => unary_cases(&mut c, "exp", UnaryOp::Exp)?,
                "softmax2" => mix2_cases(&mut c)?,
                "layernorm" => layernorm_cases(&mut c)?,
                "attention_view" => attention_cases(&mut c, "attention_view")?,
                "attention_joint" => attention_cases(&mut c, "attention_joint")?,
                "attention_time" => attention_cases(&mut c, "attention_time")?,
                "reduce" => reduce_cases(&mut c)?,
                "permute" => copy_cases(&mut c)?,
                "mpjpe" => loss_cases(&mut c, false)?,
                "mpjve" => loss_cases(&mut c, true)?,
                "adamw" => adamw_cases(&mut c)?,
                "matmul_f16" => matmul_f16_cases(&mut c)?,
                _ => unreachable!(),
            }
        }
    }
    Ok(c.out)
}

// f32 sums of K products of O(1) values carry about sqrt(K) * 2^-24 relative
// error per output; 1e-4 relative with a 1e-5 floor leaves a wide margin for
// K <= 243 and still catches any indexing or tiling bug (errors of O(1)).
const TOL_MATMUL: Tolerance = Tolerance {
    atol: 1e-5,
    rtol: 1e-4,
};
// One rounding per element.
const TOL_ELEMENTWISE: Tolerance = Tolerance {
    atol: 1e-6,
    rtol: 1e-6,
};
// The WGSL erfc fit has 1.2e-7 fractional error; exp and tanh are within a few ulp.
const TOL_TRANSCENDENTAL: Tolerance = Tolerance {
    atol: 1e-6,
    rtol: 1e-5,
};
// Row reductions of up to 512 values, then a division by a standard deviation.
const TOL_LAYERNORM: Tolerance = Tolerance {
    atol: 1e-5,
    rtol: 1e-4,
};
// Dot products of hd values, exp, and sums over up to 243 keys.
const TOL_ATTENTION: Tolerance = Tolerance {
    atol: 1e-5,
    rtol: 1e-4,
};
// Long sums (up to 1e5 terms in chunks of 256).
const TOL_REDUCE: Tolerance = Tolerance {
    atol: 1e-4,
    rtol: 1e-5,
};

fn matmul_cases(c: &mut Ctx) -> Result<()> {
    // (batch, m, n, k, trans_a, trans_b, bias, b shared over the batch)
    let cases = [
        (1, 1, 1, 1, false, false, false, false),
        (1, 3, 17, 65, false, false, true, false),
        (1, 65, 3, 17, true, false, false, false),
        (2, 17, 243, 5, false, true, false, true),
        (3, 33, 31, 64, true, true, true, true),
        (1, 243, 65, 17, false, true, true, false),
        (4, 17, 17, 16, false, false, false, true),
        (66000, 2, 2, 3, false, false, false, true), // 66000 tiles: more than 65535 workgroups
    ];
    for (batch, m, n, k, ta, tb, has_bias, batched) in cases {
        let a_shape: Vec<usize> = if batch > 1 { vec![batch] } else { vec![] }
            .into_iter()
            .chain(if ta { [k, m] } else { [m, k] })
            .collect();
        let b_shape: Vec<usize> = if batched && batch > 1 {
            vec![batch]
        } else {
            vec![]
        }
        .into_iter()
        .chain(if tb { [n, k] } else { [k, n] })
        .collect();
        let na: usize = a_shape.iter().product();
        let nb: usize = b_shape.iter().product();
        let a = r32(&c.rand(na, -1.0, 1.0));
        let b = r32(&c.rand(nb, -1.0, 1.0));
        let bias = r32(&c.rand(n, -1.0, 1.0));
        let (g, out_shape) = matmul::geometry(&a_shape, &b_shape, ta, tb)?;
        let want = matmul::cpu::matmul_naive(&g, &a, &b, has_bias.then_some(&bias[..]));
        let (ta_t, tb_t, bias_t) = (c.t(&a_shape, &a)?, c.t(&b_shape, &b)?, c.t(&[n], &bias)?);
        let got = matmul::forward(&ta_t, &tb_t, has_bias.then_some(&bias_t), ta, tb)?;
        let label = format!(
            "{}{a_shape:?}x{b_shape:?}{}",
            if ta || tb {
                format!("ta={} tb={} ", ta as u8, tb as u8)
            } else {
                String::new()
            },
            if has_bias { "+bias" } else { "" }
        );
        c.check(
            "matmul",
            Pass::Forward,
            label.clone(),
            &got,
            &want,
            TOL_MATMUL,
        )?;
        if batch > 100 {
            continue; // the backward of the huge-batch case repeats the small ones
        }
        // Backward: dA, dB, dbias from the f64 reference of the same transposed products.
        let dc = r32(&c.rand(out_shape.iter().product(), -1.0, 1.0));
        let dc_t = c.t(&out_shape, &dc)?;
        let [da, db, dbias] = matmul::backward(
            &dc_t,
            &ta_t,
            &tb_t,
            has_bias,
            ta,
            tb,
            [true, true, has_bias],
        )?;
        let (wa, wb, wbias) = matmul_grads_ref(&g, &a, &b, &dc);
        c.check(
            "matmul",
            Pass::Backward,
            format!("{label} dA"),
            &da.unwrap(),
            &wa,
            TOL_MATMUL,
        )?;
        c.check(
            "matmul",
            Pass::Backward,
            format!("{label} dB"),
            &db.unwrap(),
            &wb,
            TOL_MATMUL,
        )?;
        if has_bias {
            c.check(
                "matmul",
                Pass::Backward,
                format!("{label} dbias"),
                &dbias.unwrap(),
                &wbias,
                TOL_MATMUL,
            )?;
        }
    }
    Ok(())
}

/// Mixed precision's matmul (f16 products, f32 accumulation) against the f64
/// product, on the CPU twin or a GPU with SHADER_F16 (skipped on one without).
fn matmul_f16_cases(c: &mut Ctx) -> Result<()> {
    if c.dev.gpu().is_some_and(|g| !g.has_f16()) {
        return Ok(());
    }
    for (batch, m, n, k, ta, tb) in [
        (1, 3, 17, 65, false, false),
        (2, 33, 31, 64, true, true),
        (1, 243, 65, 17, false, true),
    ] {
        let a_shape: Vec<usize> = if batch > 1 { vec![batch] } else { vec![] }
            .into_iter()
            .chain(if ta { [k, m] } else { [m, k] })
            .collect();
        let b_shape: Vec<usize> = if batch > 1 { vec![batch] } else { vec![] }
            .into_iter()
            .chain(if tb { [n, k] } else { [k, n] })
            .collect();
        let a = r32(&c.rand(a_shape.iter().product(), -1.0, 1.0));
        let b = r32(&c.rand(b_shape.iter().product(), -1.0, 1.0));
        let (g, _) = matmul::geometry(&a_shape, &b_shape, ta, tb)?;
        let want = matmul::cpu::matmul_naive(&g, &a, &b, None);
        let got = matmul::forward_f16(&c.t(&a_shape, &a)?, &c.t(&b_shape, &b)?, None, ta, tb)?;
        // Each of the K products of values in [-1, 1] is off by at most (1 + 2^-11)^3 - 1
        // (both operands and the product rounded to f16), the f32 sum adds K 2^-24, and an
        // underflowing product loses < 2^-25: a bound on the absolute error.
        let kf = k as f64;
        let atol =
            ((1.0 + 2f64.powi(-11)).powi(3) - 1.0 + kf * 2f64.powi(-24)) * kf + kf * 2f64.powi(-25);
        c.check(
            "matmul_f16",
            Pass::Forward,
            format!("{a_shape:?}x{b_shape:?} ta={} tb={}", ta as u8, tb as u8),
            &got,
            &want,
            Tolerance { atol, rtol: 0.0 },
        )?;
    }
    Ok(())
}

/// Gradients of C = op(A) op(B) + bias by direct summation (f64).
pub fn matmul_grads_ref(
    g: &matmul::Geometry,
    a: &[f64],
    b: &[f64],
    dc: &[f64],
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let [a_rs, a_cs, b_rs, b_cs, a_bs, b_bs, c_bs] = g.strides();
    let (mut da, mut db, mut dbias) = (vec![0.0; a.len()], vec![0.0; b.len()], vec![0.0; g.n]);
    for bt in 0..g.batch {
        for i in 0..g.m {
            for j in 0..g.n {
                let d = dc[bt * c_bs + i * g.n + j];
                dbias[j] += d;
                for kk in 0..g.k {
                    da[bt * a_bs + i * a_rs + kk * a_cs] += d * b[bt * b_bs + kk * b_rs + j * b_cs];
                    db[bt * b_bs + kk * b_rs + j * b_cs] += d * a[bt * a_bs + i * a_rs + kk * a_cs];
                }
            }
        }
    }
    (da, db, dbias)
}

/// A binary case: the two operand shapes, the op, and its (atol, rtol).
type BinaryCase = (&'static [usize], &'static [usize], BinaryOp, f32, f32);

fn elementwise_cases(c: &mut Ctx) -> Result<()> {
    let cases: [BinaryCase; 7] = [
        (&[17, 65], &[65], BinaryOp::Add, 1.0, 1.0),
        (&[2, 3, 17, 5], &[3, 1, 5], BinaryOp::Mul, 1.0, 1.0),
        (&[3, 243], &[3, 243], BinaryOp::Sub, 1.0, 1.0),
        (&[5, 7], &[1], BinaryOp::Add, 0.5, 2.0), // scaled residual add with a scalar
        (&[2, 27, 17, 8], &[27, 1, 8], BinaryOp::Add, 1.0, 1.0), // temp_embed style
        (&[1], &[1], BinaryOp::Mul, 1.0, 1.0),
        (&[6, 4], &[6, 1], BinaryOp::Div, 1.0, 1.0), // row normalisation (b kept away from 0 below)
    ];
    for (ash, bsh, op, sa, sb) in cases {
        let (na, nb) = (ash.iter().product(), bsh.iter().product());
        let a = r32(&c.rand(na, -2.0, 2.0));
        let mut b = r32(&c.rand(nb, -2.0, 2.0));
        if op == BinaryOp::Div {
            b.iter_mut()
                .for_each(|v| *v = (v.abs() + 0.5) as f32 as f64);
        }
        let pl = binary::plan(ash, bsh)?;
        let want = binary::cpu::binary(&a, &b, &pl, op, sa, sb);
        let (at, bt) = (c.t(ash, &a)?, c.t(bsh, &b)?);
        let got = binary::forward_scaled(&at, &bt, op, sa, sb)?;
        let label = format!("{op:?} {ash:?},{bsh:?}");
        c.check(
            "elementwise",
            Pass::Forward,
            label.clone(),
            &got,
            &want,
            TOL_ELEMENTWISE,
        )?;
        if sa != 1.0 || sb != 1.0 {
            continue;
        }
        let dy = r32(&c.rand(na, -1.0, 1.0));
        let dyt = c.t(ash, &dy)?;
        let [da, db] = binary::backward(&dyt, &at, &bt, op, [true, true])?;
        let (wa, wb) = binary_grads_ref(&a, &b, &dy, &pl, op);
        c.check(
            "elementwise",
            Pass::Backward,
            format!("{label} da"),
            &da.unwrap(),
            &wa,
            TOL_ELEMENTWISE,
        )?;
        c.check(
            "elementwise",
            Pass::Backward,
            format!("{label} db"),
            &db.unwrap(),
            &wb,
            TOL_REDUCE,
        )?;
    }
    Ok(())
}

fn binary_grads_ref(
    a: &[f64],
    b: &[f64],
    dy: &[f64],
    pl: &binary::Plan,
    op: BinaryOp,
) -> (Vec<f64>, Vec<f64>) {
    let idx: Vec<f64> = (0..b.len()).map(|i| i as f64).collect();
    let bi = binary::cpu::binary(&vec![0.0; a.len()], &idx, pl, BinaryOp::Add, 1.0, 1.0);
    let mut da = vec![0.0; a.len()];
    let mut db = vec![0.0; b.len()];
    for i in 0..a.len() {
        let j = bi[i] as usize;
        match op {
            BinaryOp::Add => {
                da[i] = dy[i];
                db[j] += dy[i];
            }
            BinaryOp::Sub => {
                da[i] = dy[i];
                db[j] -= dy[i];
            }
            BinaryOp::Mul => {
                da[i] = dy[i] * b[j];
                db[j] += dy[i] * a[i];
            }
            BinaryOp::Div => {
                da[i] = dy[i] / b[j];
                db[j] -= dy[i] * a[i] / (b[j] * b[j]);
            }
        }
    }
    (da, db)
}

fn unary_cases(c: &mut Ctx, name: &'static str, op: UnaryOp) -> Result<()> {
    let mut sizes = vec![1usize, 17, 4099];
    if name == "gelu" {
        sizes.push(65535 * 256 + 3); // more than 65535 workgroups of 256
    }
    for n in sizes {
        let x = r32(&c.rand(n, -8.0, 8.0));
        let want = unary::cpu::forward(&x, op);
        let xt = c.t(&[n], &x)?;
        let got = unary::forward(&xt, op)?;
        c.check(
            name,
            Pass::Forward,
            format!("[{n}]"),
            &got,
            &want,
            TOL_TRANSCENDENTAL,
        )?;
        let dy = r32(&c.rand(n, -1.0, 1.0));
        let saved_is_y = matches!(op, UnaryOp::Tanh | UnaryOp::Exp);
        let saved = if saved_is_y { r32(&want) } else { x.clone() };
        let wd = unary::cpu::backward(&dy, &saved, op);
        let saved_t = if saved_is_y { got.clone() } else { xt.clone() };
        let gd = unary::backward(&c.t(&[n], &dy)?, &saved_t, op)?;
        c.check(
            name,
            Pass::Backward,
            format!("[{n}]"),
            &gd,
            &wd,
            TOL_TRANSCENDENTAL,
        )?;
    }
    // scale, checked under elementwise
    let x = r32(&c.rand(65, -3.0, 3.0));
    let got = unary::forward(&c.t(&[65], &x)?, UnaryOp::Scale(-0.37))?;
    let want = unary::cpu::forward(&x, UnaryOp::Scale(-0.37));
    if name == "gelu" {
        c.check(
            "elementwise",
            Pass::Forward,
            "scale [65]".into(),
            &got,
            &want,
            TOL_ELEMENTWISE,
        )?;
    }
    Ok(())
}

fn mix2_cases(c: &mut Ctx) -> Result<()> {
    for (rows, ch) in [(1usize, 1usize), (51, 65), (17, 512)] {
        let l = r32(&c.rand(rows * 2, -4.0, 4.0));
        let a = r32(&c.rand(rows * ch, -1.0, 1.0));
        let b = r32(&c.rand(rows * ch, -1.0, 1.0));
        let dy = r32(&c.rand(rows * ch, -1.0, 1.0));
        let (lt, at, bt) = (
            c.t(&[rows, 2], &l)?,
            c.t(&[rows, ch], &a)?,
            c.t(&[rows, ch], &b)?,
        );
        let got = mix2::forward(&lt, &at, &bt)?;
        c.check(
            "softmax2",
            Pass::Forward,
            format!("[{rows},2],[{rows},{ch}]"),
            &got,
            &mix2::cpu::forward(&l, &a, &b, ch),
            TOL_TRANSCENDENTAL,
        )?;
        let [dl, da, db] = mix2::backward(&c.t(&[rows, ch], &dy)?, &lt, &at, &bt)?;
        let (wl, wa, wb) = mix2::cpu::backward(&dy, &l, &a, &b, ch);
        c.check(
            "softmax2",
            Pass::Backward,
            format!("[{rows},{ch}] dlogits"),
            &dl,
            &wl,
            TOL_LAYERNORM,
        )?;
        c.check(
            "softmax2",
            Pass::Backward,
            format!("[{rows},{ch}] da"),
            &da,
            &wa,
            TOL_TRANSCENDENTAL,
        )?;
        c.check(
            "softmax2",
            Pass::Backward,
            format!("[{rows},{ch}] db"),
            &db,
            &wb,
            TOL_TRANSCENDENTAL,
        )?;
    }
    Ok(())
}

fn layernorm_cases(c: &mut Ctx) -> Result<()> {
    for (rows, ch) in [(1usize, 1usize), (3, 17), (65, 243), (2, 512)] {
        let x = r32(&c.rand(rows * ch, -3.0, 3.0));
        let gm = r32(&c.rand(ch, 0.5, 1.5));
        let bt = r32(&c.rand(ch, -0.5, 0.5));
        let dy = r32(&c.rand(rows * ch, -1.0, 1.0));
        let eps = 1e-6;
        let (xt, gt, btt) = (c.t(&[rows, ch], &x)?, c.t(&[ch], &gm)?, c.t(&[ch], &bt)?);
        let (y, saved) = layernorm::forward(&xt, &gt, &btt, eps as f32)?;
        let (wy, wm, wr) = layernorm::cpu::forward(&x, &gm, &bt, ch, eps as f32 as f64);
        let label = format!("[{rows},{ch}]");
        c.check(
            "layernorm",
            Pass::Forward,
            label.clone(),
            &y,
            &wy,
            TOL_LAYERNORM,
        )?;
        // C = 1 has zero variance: rstd = 1/sqrt(eps) = 1000 amplifies rounding of x - mean; its y is checked.
        let (dx, aff) = layernorm::backward(&c.t(&[rows, ch], &dy)?, &xt, &gt, &saved, true, true)?;
        let (wdx, wdg, wdb) = layernorm::cpu::backward(&dy, &x, &gm, &wm, &wr, ch);
        let (dg, db) = aff.unwrap();
        if ch > 1 {
            c.check(
                "layernorm",
                Pass::Backward,
                format!("{label} dx"),
                &dx.unwrap(),
                &wdx,
                TOL_LAYERNORM,
            )?;
        }
        c.check(
            "layernorm",
            Pass::Backward,
            format!("{label} dgamma"),
            &dg,
            &wdg,
            TOL_LAYERNORM,
        )?;
        c.check(
            "layernorm",
            Pass::Backward,
            format!("{label} dbeta"),
            &db,
            &wdb,
            TOL_LAYERNORM,
        )?;
    }
    Ok(())
}

fn attention_cases(c: &mut Ctx, name: &'static str) -> Result<()> {
    // (outer, len, inner, heads, channels, masked)
    let cases: Vec<(usize, usize, usize, usize, usize, bool)> = match name {
        "attention_view" => vec![
            (6, 4, 1, 2, 16, true),
            (3, 1, 1, 1, 3, true),
            (4, 8, 1, 4, 68, true),
        ],
        "attention_joint" => vec![
            (3, 17, 1, 4, 64, false),
            (2, 17, 1, 1, 65, false),
            (1, 3, 1, 8, 16, false),
        ],
        _ => vec![
            (2, 27, 17, 2, 16, false),
            (1, 243, 3, 1, 8, false),
            (2, 5, 3, 2, 6, true),
        ],
    };
    for (outer, len, inner, heads, ch, masked) in cases {
        let g = AttnGeometry::fused(outer, len, inner, heads, ch)?;
        let rows = g.rows();
        let qkv = r32(&c.rand(rows * 3 * ch, -1.5, 1.5));
        let mask: Option<Vec<f64>> = masked.then(|| {
            (0..rows)
                .map(|r| {
                    let o = r / (len * inner);
                    // The first group is fully masked (its rows must come out zero); elsewhere ~30% masked.
                    if (o == 0 && r % inner == 0) || c.rng.random_bool(0.3) {
                        0.0
                    } else {
                        1.0
                    }
                })
                .collect()
        });
        let shape = [rows, 3 * ch];
        let qt = c.t(&shape, &qkv)?;
        let mt = mask.as_ref().map(|m| c.t(&[rows], m)).transpose()?;
        let (o, lse) = attention::forward(&qt, mt.as_ref(), &g)?;
        let (wo, wl) = attention::cpu::forward(&qkv, mask.as_deref(), &g);
        let label = format!(
            "[{outer},{len},{inner}] H={heads} hd={}{}",
            g.head_dim,
            if masked { " masked" } else { "" }
        );
        c.check(name, Pass::Forward, label.clone(), &o, &wo, TOL_ATTENTION)?;
        let d_o = r32(&c.rand(rows * ch, -1.0, 1.0));
        let dq = attention::backward(&c.t(&[rows, ch], &d_o)?, &qt, mt.as_ref(), &o, &lse, &g)?;
        let wd = attention::cpu::backward(&d_o, &qkv, mask.as_deref(), &wl, &wo, &g);
        c.check(
            name,
            Pass::Backward,
            format!("{label} dqkv"),
            &dq,
            &wd,
            TOL_ATTENTION,
        )?;
    }
    Ok(())
}

fn reduce_cases(c: &mut Ctx) -> Result<()> {
    for n in [1usize, 255, 257, 70_001] {
        let x = r32(&c.rand(n, -1.0, 1.0));
        let xt = c.t(&[n], &x)?;
        c.check(
            "reduce",
            Pass::Forward,
            format!("sum [{n}]"),
            &reduce::sum(&xt)?,
            &[x.iter().sum()],
            TOL_REDUCE,
        )?;
        c.check(
            "reduce",
            Pass::Forward,
            format!("sum_sq [{n}]"),
            &reduce::sum_sq(&xt)?,
            &[x.iter().map(|v| v * v).sum()],
            TOL_REDUCE,
        )?;
    }
    let parts: Vec<Vec<f64>> = [3usize, 300, 1]
        .iter()
        .map(|&n| r32(&c.rand(n, -1.0, 1.0)))
        .collect();
    let ts: Vec<Tensor> = parts
        .iter()
        .map(|p| c.t(&[p.len()], p))
        .collect::<Result<_>>()?;
    let want: f64 = parts.iter().flatten().map(|v| v * v).sum();
    c.check(
        "reduce",
        Pass::Forward,
        "sum_sq over 3 tensors".into(),
        &reduce::sum_sq_many(&ts.iter().collect::<Vec<_>>())?,
        &[want],
        TOL_REDUCE,
    )?;
    // Row sums (bias gradients) are the backward of broadcasting.
    for (rows, ch) in [(65usize, 17usize), (1, 3), (243, 1)] {
        let x = r32(&c.rand(rows * ch, -1.0, 1.0));
        let want: Vec<f64> = (0..ch)
            .map(|k| (0..rows).map(|r| x[r * ch + k]).sum())
            .collect();
        let got = binary::reduce_broadcast(&c.t(&[rows, ch], &x)?, &[ch])?;
        c.check(
            "reduce",
            Pass::Backward,
            format!("sum_rows [{rows},{ch}]"),
            &got,
            &want,
            TOL_REDUCE,
        )?;
    }
    Ok(())
}

fn copy_cases(c: &mut Ctx) -> Result<()> {
    let shape = [2usize, 3, 17, 5];
    let n = shape.iter().product();
    let x = r32(&c.rand(n, -1.0, 1.0));
    let xt = c.t(&shape, &x)?;
    let exact = Tolerance {
        atol: 0.0,
        rtol: 0.0,
    };
    for perm in [[0usize, 2, 1, 3], [3, 2, 1, 0], [0, 1, 2, 3]] {
        let got = copy::permute(&xt, &perm)?;
        let out: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
        let mut want = vec![0.0; n];
        for (i, w) in want.iter_mut().enumerate() {
            let mut rem = i;
            let mut idx = [0usize; 4];
            for k in (0..4).rev() {
                idx[k] = rem % out[k];
                rem /= out[k];
            }
            let mut src = [0usize; 4];
            for k in 0..4 {
                src[perm[k]] = idx[k];
            }
            *w = x[((src[0] * shape[1] + src[1]) * shape[2] + src[2]) * shape[3] + src[3]];
        }
        c.check(
            "permute",
            Pass::Forward,
            format!("{shape:?} perm {perm:?}"),
            &got,
            &want,
            exact,
        )?;
        // Backward = inverse permute: restores x.
        let back = copy::permute(&got, &copy::inverse_perm(&perm))?;
        c.check(
            "permute",
            Pass::Backward,
            format!("{shape:?} perm {perm:?}"),
            &back,
            &x,
            exact,
        )?;
    }
    // Concatenation along the last axis and its backward (slices).
    let y = r32(&c.rand(2 * 3 * 17 * 2, -1.0, 1.0));
    let yt = c.t(&[2, 3, 17, 2], &y)?;
    let cat = copy::concat(&[&xt, &yt], 3)?;
    let want: Vec<f64> = (0..2 * 3 * 17)
        .flat_map(|r| {
            x[r * 5..r * 5 + 5]
                .iter()
                .chain(&y[r * 2..r * 2 + 2])
                .copied()
                .collect::<Vec<_>>()
        })
        .collect();
    c.check(
        "permute",
        Pass::Forward,
        "concat [2,3,17,5]+[2,3,17,2] axis 3".into(),
        &cat,
        &want,
        exact,
    )?;
    let back = copy::slice(&cat, 3, 5, 2)?;
    c.check(
        "permute",
        Pass::Backward,
        "slice [2,3,17,7] axis 3 5..7".into(),
        &back,
        &y,
        exact,
    )?;
    let un = copy::unslice(&back, &[2, 3, 17, 7], 3, 5)?;
    let want_un: Vec<f64> = (0..2 * 3 * 17)
        .flat_map(|r| {
            [0.0; 5]
                .iter()
                .chain(&y[r * 2..r * 2 + 2])
                .copied()
                .collect::<Vec<_>>()
        })
        .collect();
    c.check(
        "permute",
        Pass::Backward,
        "unslice into [2,3,17,7]".into(),
        &un,
        &want_un,
        exact,
    )?;
    Ok(())
}

fn loss_cases(c: &mut Ctx, velocity: bool) -> Result<()> {
    let name = if velocity { "mpjve" } else { "mpjpe" };
    for (b, t, j, pad) in [
        (1usize, 2usize, 1usize, 0usize),
        (2, 27, 17, 5),
        (3, 36, 17, 0),
    ] {
        let n = b * t * j * 3;
        let p = r32(&c.rand(n, -1.0, 1.0));
        let q = r32(&c.rand(n, -1.0, 1.0));
        // The last `pad` frames of each sequence are padding (weight 0).
        let w: Vec<f32> = (0..b * t)
            .map(|i| if i % t >= t - pad { 0.0 } else { 1.0 })
            .collect();
        let shape = [b, t, j, 3];
        let (pt, qt) = (c.t(&shape, &p)?, c.t(&shape, &q)?);
        let (got, saved) = if velocity {
            loss::mpjve(&pt, &qt, Some(&w))?
        } else {
            loss::mpjpe(&pt, &qt, Some(&w))?
        };
        let w64: Vec<f64> = w.iter().map(|&v| v as f64).collect();
        let raw = if velocity {
            loss::cpu::mpjve(&p, &q, &w, b, t, j)
        } else {
            loss::cpu::mpjpe(&p, &q, &w, j)
        };
        let label = format!("{shape:?} pad {pad}");
        c.check(
            name,
            Pass::Forward,
            label.clone(),
            &got,
            &[raw * saved.inv_norm as f64],
            TOL_ATTENTION,
        )?;
        let g = Tensor::from_vec(c.dev, &[1], vec![0.7])?;
        let (gd, wd) = if velocity {
            (
                loss::mpjve_backward(&g, &pt, &qt, &saved)?,
                loss::cpu::mpjve_backward(0.7f32 as f64, &p, &q, &w64, b, t, j, saved.inv_norm),
            )
        } else {
            (
                loss::mpjpe_backward(&g, &pt, &qt, &saved)?,
                loss::cpu::mpjpe_backward(0.7f32 as f64, &p, &q, &w64, j, saved.inv_norm),
            )
        };
        c.check(name, Pass::Backward, label, &gd, &wd, TOL_ATTENTION)?;
    }
    Ok(())
}

fn adamw_cases(c: &mut Ctx) -> Result<()> {
    for (n, clip, step) in [
        (1usize, None, 1u64),
        (1000, Some(1.0f32), 3),
        (4099, Some(0.01), 10),
    ] {
        let p = r32(&c.rand(n, -1.0, 1.0));
        let g = r32(&c.rand(n, -2.0, 2.0));
        let m = r32(&c.rand(n, -0.1, 0.1));
        let v = r32(&c.rand(n, 0.0, 0.1));
        let gsq: f64 = g.iter().map(|x| x * x).sum::<f64>() as f32 as f64;
        let cfg = adamw::AdamWConfig {
            lr: 1e-2,
            weight_decay: 0.05,
            max_grad_norm: clip,
            ..Default::default()
        };
        let (bc1, bc2) = (
            1.0 - (cfg.beta1 as f64).powi(step as i32),
            1.0 - (cfg.beta2 as f64).powi(step as i32),
        );
        let (mut wp, mut wm, mut wv) = (p.clone(), m.clone(), v.clone());
        adamw::cpu::step(&mut wp, &g, &mut wm, &mut wv, gsq, bc1, bc2, &cfg);
        let (mut pt, gt, mut mt, mut vt) = (
            c.t(&[n], &p)?,
            c.t(&[n], &g)?,
            c.t(&[n], &m)?,
            c.t(&[n], &v)?,
        );
        let gsq_t = Tensor::from_vec(c.dev, &[1], vec![gsq as f32])?;
        adamw::step(&mut pt, &gt, &mut mt, &mut vt, &gsq_t, step, &cfg)?;
        let label = format!("[{n}] step {step} clip {clip:?}");
        // sqrt and division per element; v near 0 makes the update sensitive, hence 1e-5.
        let tol = Tolerance {
            atol: 1e-6,
            rtol: 1e-5,
        };
        c.check(
            "adamw",
            Pass::Forward,
            format!("{label} param"),
            &pt,
            &wp,
            tol,
        )?;
        c.check("adamw", Pass::Forward, format!("{label} m"), &mt, &wm, tol)?;
        c.check("adamw", Pass::Forward, format!("{label} v"), &vt, &wv, tol)?;
    }
    Ok(())
}

/// The results as a table: one row per case (kernel, pass, shape, errors,
/// PASS/FAIL) with the first mismatches under a failed case, and a summary line.
pub fn table(device: &str, results: &[CaseResult]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "device: {device}");
    let _ = writeln!(
        s,
        "{:<16} {:<9} {:<52} {:>11} {:>11}  result",
        "kernel", "pass", "shape", "max abs err", "max rel err"
    );
    for r in results {
        let pass = match r.pass {
            Pass::Forward => "forward",
            Pass::Backward => "backward",
        };
        let _ = writeln!(
            s,
            "{:<16} {:<9} {:<52} {:>11.3e} {:>11.3e}  {}",
            r.kernel,
            pass,
            r.shape,
            r.max_abs_err,
            r.max_rel_err,
            if r.ok { "PASS" } else { "FAIL" }
        );
        for m in &r.mismatches {
            let _ = writeln!(s, "    {m}");
        }
    }
    let failed = results.iter().filter(|r| !r.ok).count();
    let _ = writeln!(s, "{} passed, {} failed", results.len() - failed, failed);
    s
}
