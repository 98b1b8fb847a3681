//! The named layouts of receptive fields (`body.fields`), resolved to explicit centres when a
//! configuration is validated, so that the configuration in force lists every centre.

/// The 20 face centres of a regular icosahedron (vertices: cyclic permutations of (0, ±1, ±φ)),
/// projected onto a sphere of `radius_mm` about the origin.
pub fn icosahedron_fields(radius_mm: f64) -> Vec<[f64; 3]> {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut vertices = Vec::with_capacity(12);
    for a in [-1.0, 1.0] {
        for b in [-phi, phi] {
            vertices.push([0.0, a, b]);
            vertices.push([a, b, 0.0]);
            vertices.push([b, 0.0, a]);
        }
    }
    let dist2 = |p: &[f64; 3], q: &[f64; 3]| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>();
    let mut faces = Vec::with_capacity(20);
    for i in 0..12 {
        for j in i + 1..12 {
            for k in j + 1..12 {
                let edge = |a: usize, b: usize| (dist2(&vertices[a], &vertices[b]) - 4.0).abs() < 1e-9;
                if edge(i, j) && edge(j, k) && edge(i, k) {
                    let c: [f64; 3] = std::array::from_fn(|d| vertices[i][d] + vertices[j][d] + vertices[k][d]);
                    let n = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
                    faces.push([c[0] / n * radius_mm, c[1] / n * radius_mm, c[2] / n * radius_mm]);
                }
            }
        }
    }
    faces
}

/// Two field centres per face of an axis-aligned cube of edge `edge_mm` about the origin: the face
/// centre ± edge/4 (25 mm for the reference cube) along the face's next axis in cyclic order
/// (x-faces along y, y-faces along z, z-faces along x).
pub fn two_per_face_fields(edge_mm: f64) -> Vec<[f64; 3]> {
    let h = edge_mm / 2.0;
    let offset = edge_mm / 4.0;
    let mut out = Vec::with_capacity(12);
    for axis in 0..3 {
        let next = (axis + 1) % 3;
        for side in [-1.0, 1.0] {
            for along in [-offset, offset] {
                let mut p = [0.0; 3];
                p[axis] = side * h;
                p[next] = along;
                out.push(p);
            }
        }
    }
    out
}
