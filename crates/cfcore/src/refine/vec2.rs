//! Plane vectors and quads as `[f64; 2]` arrays: the small helpers every stage uses.

pub(super) type P2 = [f64; 2];
pub(super) type M2 = [[f64; 2]; 2];

pub(super) fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}

pub(super) fn cross(a: P2, b: P2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

pub(super) fn mat_vec(m: &M2, v: P2) -> P2 {
    [
        m[0][0] * v[0] + m[0][1] * v[1],
        m[1][0] * v[0] + m[1][1] * v[1],
    ]
}

pub(super) fn norm(v: P2) -> f64 {
    v[0].hypot(v[1])
}

/// Twice the signed area of a quad.
pub(super) fn area2(c: &[P2; 4]) -> f64 {
    (0..4).map(|i| cross(c[i], c[(i + 1) % 4])).sum()
}

pub(super) fn is_convex(c: &[P2; 4], sign: f64) -> bool {
    (0..4).all(|i| {
        let e1 = sub(c[(i + 1) % 4], c[i]);
        let e2 = sub(c[(i + 2) % 4], c[(i + 1) % 4]);
        cross(e1, e2) * sign > 0.0
    })
}
