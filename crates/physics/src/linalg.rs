//! The few fixed-size matrix operations the 5-state filter needs (row-major arrays, no allocation).

/// A 5 × 5 matrix, row-major.
pub(crate) type M5 = [[f64; 5]; 5];

/// A 3 × 3 matrix, row-major.
pub(crate) type M3 = [[f64; 3]; 3];

pub(crate) fn identity5() -> M5 {
    let mut m = [[0.0; 5]; 5];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    m
}

pub(crate) fn mul5(a: &M5, b: &M5) -> M5 {
    let mut c = [[0.0; 5]; 5];
    for i in 0..5 {
        for j in 0..5 {
            c[i][j] = (0..5).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

pub(crate) fn transpose5(a: &M5) -> M5 {
    let mut t = [[0.0; 5]; 5];
    for i in 0..5 {
        for j in 0..5 {
            t[i][j] = a[j][i];
        }
    }
    t
}

/// `a · b · aᵀ`.
pub(crate) fn sandwich5(a: &M5, b: &M5) -> M5 {
    mul5(&mul5(a, b), &transpose5(a))
}

pub(crate) fn add5(a: &M5, b: &M5) -> M5 {
    let mut c = *a;
    for i in 0..5 {
        for j in 0..5 {
            c[i][j] += b[i][j];
        }
    }
    c
}

/// `(a + aᵀ) / 2`: removes the asymmetry that rounding adds to a covariance.
pub(crate) fn symmetrize5(a: &M5) -> M5 {
    let mut s = *a;
    for i in 0..5 {
        for j in 0..i {
            let m = 0.5 * (a[i][j] + a[j][i]);
            s[i][j] = m;
            s[j][i] = m;
        }
    }
    s
}

/// The inverse of a 3 × 3 matrix by cofactors, or `None` when it is singular or not finite.
pub(crate) fn inverse3(m: &M3) -> Option<M3> {
    let c00 = m[1][1] * m[2][2] - m[1][2] * m[2][1];
    let c01 = m[1][2] * m[2][0] - m[1][0] * m[2][2];
    let c02 = m[1][0] * m[2][1] - m[1][1] * m[2][0];
    let det = m[0][0] * c00 + m[0][1] * c01 + m[0][2] * c02;
    if !det.is_finite() || det.abs() < f64::MIN_POSITIVE {
        return None;
    }
    let inv = 1.0 / det;
    Some([
        [
            c00 * inv,
            (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * inv,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * inv,
        ],
        [
            c01 * inv,
            (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * inv,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * inv,
        ],
        [
            c02 * inv,
            (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * inv,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * inv,
        ],
    ])
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // matrix checks read best indexed by (row, column)
mod tests {
    use super::*;

    #[test]
    fn inverse3_times_matrix_is_identity() {
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, -0.2], [0.5, -0.2, 2.0]];
        let inv = inverse3(&m).expect("invertible");
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| m[i][k] * inv[k][j]).sum();
                assert!((v - f64::from(u8::from(i == j))).abs() < 1e-12);
            }
        }
        assert!(inverse3(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]).is_none());
    }

    #[test]
    fn products() {
        let mut a = identity5();
        a[0][1] = 2.0;
        let b = mul5(&a, &transpose5(&a));
        assert_eq!(b[0][0], 5.0);
        assert_eq!(b[0][1], 2.0);
        assert_eq!(sandwich5(&a, &identity5()), b);
        assert_eq!(symmetrize5(&add5(&a, &identity5()))[1][0], 1.0);
    }
}
