//! The proximity hull: a classical, non-learned reconstruction by free-space
//! carving from posed scans (the baseline a network has to beat).
//!
//! A site whose response is zero certifies that no surface lies within d_max of
//! it over its sensing hemisphere (every ray of the geometric prior missed), so
//! that half-ball is free space; the sensor's own body is free space at every
//! pose; and so is everything outside the workspace. What no view carved away
//! is the hull, meshed by marching cubes. It contains the object wherever the
//! certificates hold, and is larger than it where no view looked.

use glam::DVec3;
use proximity3d_geometry::isosurface::{marching_cubes, Grid};
use proximity3d_geometry::{MeshBvh, TriMesh};
use proximity3d_sensor::{Pose, SensingManifold};
use rayon::prelude::*;

use crate::scan_set::ScanSet;

/// Settings of the carving.
#[derive(Debug, Clone, Copy)]
pub struct HullOptions {
    /// Voxels per workspace side.
    pub resolution: usize,
    /// Side of the cubic workspace centred on the origin (m).
    pub workspace: f64,
    /// The prior's d_max (m): the radius a zero response certifies.
    pub d_max: f64,
    /// Responses at or below this count as zero.
    pub zero: f32,
    /// The half-balls are shrunk by this (m) and start this far above the
    /// tangent plane: the K rays sample the hemisphere, they do not cover it.
    pub margin: f64,
    /// Keep only the uncarved components that some response points at (a vertex
    /// within d_max in front of a site that felt something); corners of the
    /// workspace no view reached are dropped. If none qualifies, the largest stays.
    pub supported_only: bool,
}

impl Default for HullOptions {
    fn default() -> Self {
        HullOptions {
            resolution: 96,
            workspace: 0.14,
            d_max: 0.03,
            zero: 0.0,
            margin: 0.001,
            supported_only: true,
        }
    }
}

/// A region of free space: its depth at p (positive inside), and its bounds.
enum Carve {
    HalfBall {
        centre: DVec3,
        normal: DVec3,
        radius: f64,
    },
    /// The sensor body at a pose: `to_sensor` maps the object frame into it.
    Body {
        pose: Pose,
        to_sensor: Pose,
        lo: DVec3,
        hi: DVec3,
    },
}

/// The hull of views `views` of a scan set. The radius a zero response
/// certifies is the d_max the scans were simulated with (their `prior`
/// metadata); scans that record none (measured ones) use `opts.d_max`. An
/// unreadable record, a view index past the scans, or fields in other than
/// proximity units is an error.
pub fn hull_of_scans(
    sensor: &SensingManifold,
    scans: &ScanSet,
    views: &[usize],
    opts: &HullOptions,
) -> Result<TriMesh, String> {
    if let Some(&k) = views.iter().find(|&&k| k >= scans.views()) {
        return Err(format!("view {k} is past the {} views", scans.views()));
    }
    // A zero field certifies free space only in proximity units.
    scans
        .check_field_units(&proximity3d_sensor::FieldUnits::Proximity)
        .map_err(|e| format!("{e} (the hull carves by proximity fields)"))?;
    let d_max = scans.prior_config()?.map_or(opts.d_max, |p| p.d_max);
    let poses: Vec<Pose> = views.iter().map(|&k| scans.poses[k]).collect();
    let fields: Vec<Vec<f32>> = views.iter().map(|&k| scans.fields[k].clone()).collect();
    Ok(proximity_hull(
        sensor,
        &poses,
        &fields,
        &HullOptions { d_max, ..*opts },
    ))
}

/// The hull of the given views (poses and fields in the object frame).
pub fn proximity_hull(
    sensor: &SensingManifold,
    poses: &[Pose],
    fields: &[Vec<f32>],
    opts: &HullOptions,
) -> TriMesh {
    let res = opts.resolution.max(2);
    let half = 0.5 * opts.workspace;
    let grid = Grid::cube(DVec3::ZERO, half, res);
    let mut carves = Vec::new();
    let mut bodies = Vec::new();
    for (pose, field) in poses.iter().zip(fields) {
        for (j, &g) in field.iter().enumerate() {
            if g <= opts.zero {
                carves.push(Carve::HalfBall {
                    centre: pose.apply(sensor.sites[j]),
                    normal: pose.apply_vector(sensor.normal(j)),
                    radius: opts.d_max - opts.margin,
                });
            }
        }
        if let Some(body) = &sensor.surface {
            let b = body.bbox();
            bodies.push(Carve::Body {
                pose: *pose,
                to_sensor: pose.inverse(),
                lo: b.min,
                hi: b.max,
            });
        }
    }
    // The bodies last: they are tested only where no half-ball carved already
    // (a signed distance to the body costs far more than a half-ball).
    carves.extend(bodies);
    let bvh = sensor.surface.clone().map(MeshBvh::new);
    // Object-frame bounds of each carve, to visit only the voxels it can reach.
    let bounds: Vec<(DVec3, DVec3)> = carves
        .iter()
        .map(|c| match c {
            Carve::HalfBall { centre, radius, .. } => (
                *centre - DVec3::splat(*radius),
                *centre + DVec3::splat(*radius),
            ),
            Carve::Body { pose, lo, hi, .. } => {
                let mut a = DVec3::splat(f64::INFINITY);
                let mut b = DVec3::splat(f64::NEG_INFINITY);
                for c in 0..8 {
                    let p = DVec3::new(
                        if c & 1 == 0 { lo.x } else { hi.x },
                        if c & 2 == 0 { lo.y } else { hi.y },
                        if c & 4 == 0 { lo.z } else { hi.z },
                    );
                    let q = pose.apply(p);
                    a = a.min(q);
                    b = b.max(q);
                }
                (a, b)
            }
        })
        .collect();
    let n = res + 1;
    let index = |x: f64| ((x + half) / grid.cell).floor();
    // F(p) = the deepest carve at p (positive = free); negative = the hull.
    // Slabs of constant z in parallel: each writes only its own values.
    let slabs: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|k| {
            let z = grid.point(0, 0, k).z;
            let mut f: Vec<f64> = (0..n * n)
                .map(|ij| {
                    let p = grid.point(ij % n, ij / n, k);
                    // Outside the workspace is free: the box's (L∞) signed distance.
                    p.abs().max_element() - half
                })
                .collect();
            for (c, (lo, hi)) in carves.iter().zip(&bounds) {
                if z < lo.z || z > hi.z {
                    continue;
                }
                let i0 = index(lo.x).max(0.0) as usize;
                let i1 = (index(hi.x) + 1.0).min(res as f64) as usize;
                let j0 = index(lo.y).max(0.0) as usize;
                let j1 = (index(hi.y) + 1.0).min(res as f64) as usize;
                for jj in j0..=j1.min(res) {
                    for ii in i0..=i1.min(res) {
                        let p = grid.point(ii, jj, k);
                        let v = &mut f[ii + n * jj];
                        let depth = match c {
                            Carve::HalfBall {
                                centre,
                                normal,
                                radius,
                            } => {
                                let d = p - *centre;
                                (radius - d.length()).min(d.dot(*normal) - opts.margin)
                            }
                            Carve::Body { to_sensor, .. } => match &bvh {
                                Some(b) if *v <= 0.0 => -b.signed_distance(to_sensor.apply(p)),
                                _ => f64::NEG_INFINITY,
                            },
                        };
                        if depth > *v {
                            *v = depth;
                        }
                    }
                }
            }
            f
        })
        .collect();
    let values: Vec<f64> = slabs.concat();
    let mut mesh = marching_cubes(&grid, &values);
    if opts.supported_only {
        let felt: Vec<(DVec3, DVec3)> = poses
            .iter()
            .zip(fields)
            .flat_map(|(pose, field)| {
                field
                    .iter()
                    .enumerate()
                    .filter(|(_, g)| **g > opts.zero)
                    .map(|(j, _)| {
                        (
                            pose.apply(sensor.sites[j]),
                            pose.apply_vector(sensor.normal(j)),
                        )
                    })
            })
            .collect();
        keep_supported(&mut mesh, &felt, opts.d_max);
    }
    mesh
}

/// Drops the components no felt site (position, normal) points at.
fn keep_supported(mesh: &mut TriMesh, felt: &[(DVec3, DVec3)], d_max: f64) {
    let (labels, n) = mesh.components();
    if n <= 1 {
        return;
    }
    let mut verts: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (f, &l) in mesh.faces.iter().zip(&labels) {
        verts[l as usize].push(f[0]);
    }
    let keep: Vec<bool> = verts
        .par_iter()
        .map(|vs| {
            vs.iter().any(|&v| {
                let p = mesh.vertices[v as usize];
                felt.iter().any(|(x, nrm)| {
                    let d = p - *x;
                    d.length_squared() <= d_max * d_max && d.dot(*nrm) >= 0.0
                })
            })
        })
        .collect();
    if !keep.iter().any(|k| *k) {
        proximity3d_geometry::procedural::keep_largest_component(mesh);
        return;
    }
    mesh.faces = mesh
        .faces
        .iter()
        .zip(&labels)
        .filter(|(_, &l)| keep[l as usize])
        .map(|(f, _)| *f)
        .collect();
    mesh.remove_unreferenced_vertices();
}
