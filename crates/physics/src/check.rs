//! The validation table: the solver against analytic capacitances
//! (`proximity3d physics check`, docs/physics.md).

use glam::DVec3;

use crate::conductor::{check_apart, Conductor};
use crate::shapes::{cube, icosphere, plate};
use crate::{maxwell, PhysicsError, EPSILON_0};

/// One row: a computed value against its reference.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CheckRow {
    /// What was computed.
    pub case: String,
    /// Panels in the system.
    pub panels: usize,
    /// The computed value, in units of 4π ε₀ a (a the case's length scale).
    pub value: f64,
    /// The reference value, same units.
    pub reference: f64,
    /// |value − reference| / |reference|.
    pub error: f64,
    /// The largest error allowed; `None` for a convergence row that only informs.
    pub tolerance: Option<f64>,
    /// Whether the row passes (always for convergence rows).
    pub passed: bool,
    /// Solve time (s).
    pub seconds: f64,
}

/// The isolated sphere's refinement levels; the last one is held to 0.5 %.
pub const SPHERE_LEVELS: [u32; 4] = [1, 2, 3, 4];

fn row(
    case: String,
    panels: usize,
    value: f64,
    reference: f64,
    tol: Option<f64>,
    s: f64,
) -> CheckRow {
    let error = (value - reference).abs() / reference.abs();
    CheckRow {
        case,
        panels,
        value,
        reference,
        error,
        tolerance: tol,
        passed: tol.is_none_or(|t| error <= t),
        seconds: s,
    }
}

/// 4π ε₀ (F/m): the unit of the table's capacitances, per metre of size.
fn unit() -> f64 {
    4.0 * std::f64::consts::PI * EPSILON_0
}

/// The capacitances of `conductors` (in units of 4π ε₀ · 1 m) and the solve time.
fn solve(conductors: &[Conductor]) -> Result<(Vec<Vec<f64>>, f64), PhysicsError> {
    let t = std::time::Instant::now();
    let c = maxwell(conductors, 1.0)?;
    let m = c
        .matrix
        .iter()
        .map(|r| r.iter().map(|x| x / unit()).collect())
        .collect();
    Ok((m, t.elapsed().as_secs_f64()))
}

/// The isolated unit sphere at each of `levels`; C = 4π ε₀ R.
pub fn sphere_rows(levels: &[u32]) -> Result<Vec<CheckRow>, PhysicsError> {
    let mut rows = Vec::new();
    for (i, &level) in levels.iter().enumerate() {
        let s = Conductor::closed("sphere", icosphere(DVec3::ZERO, 1.0, level), 0)?;
        let n = s.panels.len();
        let (c, secs) = solve(&[s])?;
        let tol = (i + 1 == levels.len()).then_some(0.005);
        rows.push(row(
            format!("sphere, level {level}"),
            n,
            c[0][0],
            1.0,
            tol,
            secs,
        ));
    }
    Ok(rows)
}

/// The unit cube, edge-graded `n × n` per face; C = 0.6606785 · 4π ε₀ a.
pub fn cube_row(n: usize) -> Result<CheckRow, PhysicsError> {
    let c = Conductor::closed("cube", cube(1.0, n, true), 0)?;
    let panels = c.panels.len();
    let (m, s) = solve(&[c])?;
    Ok(row(
        "unit cube".into(),
        panels,
        m[0][0],
        0.660_678_5,
        Some(0.01),
        s,
    ))
}

/// The unit square plate, edge-graded `n × n`; C = 0.3667874 · 4π ε₀ a.
pub fn plate_row(n: usize) -> Result<CheckRow, PhysicsError> {
    let c = Conductor::sheet("plate", plate(1.0, n, true), 0)?;
    let panels = c.panels.len();
    let (m, s) = solve(&[c])?;
    Ok(row(
        "unit square plate".into(),
        panels,
        m[0][0],
        0.366_787_4,
        Some(0.01),
        s,
    ))
}

/// Two unit spheres with centres 3 apart (Lekner's series): C11 = 1.146287 and
/// C12 = −0.389083 in units of 4π ε₀ a.
pub fn two_sphere_rows(level: u32) -> Result<Vec<CheckRow>, PhysicsError> {
    let a = Conductor::closed("sphere 0", icosphere(DVec3::ZERO, 1.0, level), 0)?;
    let b = Conductor::closed("sphere 1", icosphere(DVec3::X * 3.0, 1.0, level), 1)?;
    let panels = a.panels.len() + b.panels.len();
    let (m, s) = solve(&[a, b])?;
    Ok(vec![
        row(
            "two spheres 3 apart, C11".into(),
            panels,
            m[0][0],
            1.146_287,
            Some(0.01),
            s,
        ),
        row(
            "two spheres 3 apart, C12".into(),
            panels,
            m[0][1],
            -0.389_083,
            Some(0.01),
            s,
        ),
    ])
}

/// The matrix properties on a three-conductor system (a sphere, a cube and a plate):
/// raw asymmetry, positive diagonal, negative off-diagonal, row sums ≥ 0. The row's
/// value is the number of violated properties (reference 0).
pub fn matrix_row() -> Result<CheckRow, PhysicsError> {
    let conductors = vec![
        Conductor::closed("sphere", icosphere(DVec3::ZERO, 0.5, 2), 0)?,
        Conductor::closed(
            "cube",
            shifted(cube(0.8, 4, true), DVec3::new(1.6, 0.0, 0.0)),
            1,
        )?,
        Conductor::sheet(
            "plate",
            shifted(plate(1.0, 8, true), DVec3::new(0.3, 0.2, 1.0)),
            2,
        )?,
    ];
    check_apart(&conductors, 1e-6)?;
    let panels = conductors.iter().map(|c| c.panels.len()).sum();
    let t = std::time::Instant::now();
    let c = maxwell(&conductors, 1.0)?;
    let m = &c.matrix;
    let n = m.len();
    let mut violated = 0;
    violated += usize::from(c.asymmetry > 0.01);
    violated += usize::from((0..n).any(|i| m[i][i] <= 0.0));
    violated += usize::from((0..n).any(|i| (0..n).any(|j| i != j && m[i][j] >= 0.0)));
    violated += usize::from((0..n).any(|i| m[i].iter().sum::<f64>() < 0.0));
    let s = t.elapsed().as_secs_f64();
    let mut r = row(
        "matrix properties (violations)".into(),
        panels,
        violated as f64,
        0.0,
        None,
        s,
    );
    r.error = violated as f64;
    r.tolerance = Some(0.0);
    r.passed = violated == 0;
    Ok(r)
}

fn shifted(mut mesh: proximity3d_geometry::TriMesh, by: DVec3) -> proximity3d_geometry::TriMesh {
    for v in &mut mesh.vertices {
        *v += by;
    }
    mesh
}

/// Every row of the table, at the sizes docs/physics.md records.
pub fn run() -> Result<Vec<CheckRow>, PhysicsError> {
    let mut rows = sphere_rows(&SPHERE_LEVELS)?;
    rows.push(cube_row(12)?);
    rows.push(plate_row(24)?);
    rows.extend(two_sphere_rows(3)?);
    rows.push(matrix_row()?);
    Ok(rows)
}
