//! Single-precision GEMM throughput of several libraries at the shapes the
//! DSTformer and STA-TFM run (2 threads, best of repeated calls, GFLOP/s).
use std::time::Instant;

fn fill(n: usize, seed: u64) -> Vec<f32> {
    (0..n)
        .map(|i| ((i as u64 * 2_654_435_761 + seed) % 1000) as f32 / 1000.0 - 0.5)
        .collect()
}

fn gflops(mut f: impl FnMut(), flop: f64) -> f64 {
    f();
    let (t0, mut best, mut it) = (Instant::now(), f64::MAX, 0);
    while it < 3 || (t0.elapsed().as_secs_f64() < 1.0 && it < 50) {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64());
        it += 1;
    }
    flop / best / 1e9
}

#[cfg(feature = "openblas")]
#[link(name = "openblas")]
extern "C" {
    fn openblas_set_num_threads(n: i32);
    fn cblas_sgemm(
        order: i32,
        ta: i32,
        tb: i32,
        m: i32,
        n: i32,
        k: i32,
        alpha: f32,
        a: *const f32,
        lda: i32,
        b: *const f32,
        ldb: i32,
        beta: f32,
        c: *mut f32,
        ldc: i32,
    );
}

fn main() {
    let lib = std::env::args().nth(1).unwrap_or_else(|| "gemm".into());
    rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build_global()
        .unwrap();
    #[cfg(feature = "openblas")]
    unsafe {
        openblas_set_num_threads(2)
    };
    // (M, N, K, weight layout): C[M, N] = A[M, K] B, B stored [N, K] (a Linear's W) or [K, N].
    let shapes = [
        (1024, 1024, 1024, false, "square 1024"),
        (2448, 768, 256, true, "mb-lite qkv, 4x36"),
        (2448, 1024, 256, true, "mb-lite fc1, 4x36"),
        (2448, 256, 1024, true, "mb-lite fc2, 4x36"),
        (4131, 1024, 256, true, "mb-lite fc1, 1x243"),
        (2448, 1024, 512, true, "mb fc1, 4x36"),
        (2448, 512, 1024, true, "mb fc2, 4x36"),
        (256, 1024, 2448, false, "mb-lite dW of fc1, 4x36"),
        (576, 1088, 1088, true, "paper fusion qkv/4, B=1"),
    ];
    for &(m, n, k, wt, label) in &shapes {
        let (a, b, mut c) = (fill(m * k, 1), fill(k * n, 2), vec![0f32; m * n]);
        let flop = 2.0 * (m * n * k) as f64;
        let (b_rs, b_cs) = if wt {
            (1isize, k as isize)
        } else {
            (n as isize, 1isize)
        };
        let g = match lib.as_str() {
            // SAFETY (all three): pointers and strides describe the buffers above.
            "gemm" => gflops(
                || unsafe {
                    gemm::gemm(
                        m,
                        n,
                        k,
                        c.as_mut_ptr(),
                        1,
                        n as isize,
                        false,
                        a.as_ptr(),
                        1,
                        k as isize,
                        b.as_ptr(),
                        b_cs,
                        b_rs,
                        1.0,
                        1.0,
                        false,
                        false,
                        false,
                        gemm::Parallelism::Rayon(0),
                    )
                },
                flop,
            ),
            "matrixmultiply" => gflops(
                || unsafe {
                    matrixmultiply::sgemm(
                        m,
                        k,
                        n,
                        1.0,
                        a.as_ptr(),
                        k as isize,
                        1,
                        b.as_ptr(),
                        b_rs,
                        b_cs,
                        0.0,
                        c.as_mut_ptr(),
                        n as isize,
                        1,
                    )
                },
                flop,
            ),
            #[cfg(feature = "openblas")]
            "openblas" => gflops(
                || unsafe {
                    let (tb, ldb) = if wt { (112, k) } else { (111, n) };
                    cblas_sgemm(
                        101,
                        111,
                        tb,
                        m as i32,
                        n as i32,
                        k as i32,
                        1.0,
                        a.as_ptr(),
                        k as i32,
                        b.as_ptr(),
                        ldb as i32,
                        0.0,
                        c.as_mut_ptr(),
                        n as i32,
                    )
                },
                flop,
            ),
            other => panic!("unknown library {other}"),
        };
        println!("{lib:>15}  {m:>4} x {k:>4} x {n:>4}  {label:<26} {g:6.0} GFLOP/s");
    }
}
