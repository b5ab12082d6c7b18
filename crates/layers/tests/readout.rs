//! `readout::bilinear_read`: the pixel convention (a cell centre reads its cell, a point between centres blends
//! them, points beyond the outer centres read the border), gradients against f64 finite differences, and refusals.

use candle_core::{DType, Device, Tensor, Var};
use layers::readout::{bilinear_read, ReadPoint};

fn map(b: usize, c: usize, h: usize, w: usize) -> Tensor {
    let n = b * c * h * w;
    let v: Vec<f64> = (0..n).map(|i| ((i * 37 % 101) as f64 - 50.0) / 25.0).collect();
    Tensor::from_vec(v, (b, c, h, w), &Device::Cpu).expect("map")
}

fn p(item: usize, col_px: f64, row_px: f64) -> ReadPoint {
    ReadPoint { item, col_px, row_px }
}

fn at(m: &Tensor, b: usize, ch: usize, r: usize, c: usize) -> f64 {
    m.get(b)
        .and_then(|t| t.get(ch)?.get(r)?.get(c)?.to_scalar::<f64>())
        .expect("value")
}

#[test]
fn cell_centres_read_their_cell_and_points_between_blend() {
    let m = map(2, 3, 4, 5);
    let stride = 4.0;
    // Cell (row 2, col 3) of item 1 is centred at image (col 14, row 10).
    let out = bilinear_read(&m, &[p(1, 14.0, 10.0), p(1, 16.0, 10.0), p(0, -50.0, 1e6)], stride).expect("read");
    assert_eq!(out.dims(), &[3, 3]);
    let v: Vec<Vec<f64>> = out.to_vec2().expect("vec");
    for (ch, ((centre, halfway), outside)) in v[0].iter().zip(&v[1]).zip(&v[2]).enumerate() {
        assert!((centre - at(&m, 1, ch, 2, 3)).abs() < 1e-12);
        let mid = 0.5 * (at(&m, 1, ch, 2, 3) + at(&m, 1, ch, 2, 4));
        assert!((halfway - mid).abs() < 1e-12, "halfway between two centres");
        assert!(
            (outside - at(&m, 0, ch, 3, 0)).abs() < 1e-12,
            "far outside: the border cell"
        );
    }
}

#[test]
fn gradients_match_finite_differences() {
    let m = map(2, 2, 3, 4);
    let points = [p(0, 3.3, 5.1), p(1, 7.9, 0.2), p(1, 7.9, 0.2), p(0, 15.0, 11.0)];
    let weights =
        Tensor::from_vec(vec![0.3f64, -1.1, 0.7, 2.0, -0.4, 1.3, 0.9, -0.8], (4, 2), &Device::Cpu).expect("weights");
    let loss = |m: &Tensor| -> Tensor {
        (bilinear_read(m, &points, 4.0).expect("read") * &weights)
            .and_then(|t| t.sum_all())
            .expect("loss")
    };
    let var = Var::from_tensor(&m).expect("var");
    let grads = loss(var.as_tensor()).backward().expect("backward");
    let g: Vec<f64> = grads
        .get(var.as_tensor())
        .expect("grad")
        .flatten_all()
        .and_then(|t| t.to_vec1())
        .expect("g");
    let base: Vec<f64> = m.flatten_all().and_then(|t| t.to_vec1()).expect("base");
    let eps = 1e-6;
    let mut worst = 0f64;
    for i in 0..base.len() {
        let shifted = |d: f64| {
            let mut v = base.clone();
            v[i] += d;
            let t = Tensor::from_vec(v, m.shape(), &Device::Cpu).expect("t");
            loss(&t).to_scalar::<f64>().expect("scalar")
        };
        let fd = (shifted(eps) - shifted(-eps)) / (2.0 * eps);
        worst = worst.max((fd - g[i]).abs());
    }
    assert!(worst < 1e-8, "max |autograd - finite difference| = {worst}");
    assert!(g.iter().any(|x| x.abs() > 0.1), "the map receives gradient");
}

#[test]
fn bad_reads_are_refused_and_f32_works() {
    let m = map(1, 2, 3, 3).to_dtype(DType::F32).expect("f32");
    assert!(
        bilinear_read(&m, &[p(1, 0.0, 0.0)], 2.0).is_err(),
        "item beyond the batch"
    );
    assert!(
        bilinear_read(&m, &[p(0, f64::NAN, 0.0)], 2.0).is_err(),
        "NaN coordinate"
    );
    assert!(bilinear_read(&m, &[p(0, 0.0, 0.0)], 0.0).is_err(), "zero stride");
    assert!(
        bilinear_read(&m.flatten_all().expect("flat"), &[], 2.0).is_err(),
        "not 4-D"
    );
    assert_eq!(bilinear_read(&m, &[], 2.0).expect("empty").dims(), &[0, 2]);
    assert_eq!(
        bilinear_read(&m, &[p(0, 1.0, 1.0)], 2.0).expect("f32").dtype(),
        DType::F32
    );
}
