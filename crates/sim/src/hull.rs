//! The proximity hull: a classical, non-learned reconstruction by free-space
//! carving from posed scans (the baseline a network has to beat).
//!
//! A site whose response is zero certifies that no surface lies within d_max of
//! it over its sensing hemisphere (every ray of the geometric prior missed), so
//! that half-ball is free space; the sensor's own body is free space at every
//! pose; and so is everything outside the workspace and outside the scan's
//! enclosure (the convex hull of the sites at every view). What no view carved
//! away is the hull, meshed by marching cubes. It contains the object wherever
//! the certificates hold, and is larger than it where no view looked.

use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use proximity3d_geometry::isosurface::{marching_cubes, Grid};
use proximity3d_geometry::{MeshBvh, TriMesh};
use proximity3d_sensor::manifold::certified_free_among;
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
    /// Keep only the uncarved components that explain some response: the one
    /// holding the hull's vertex nearest in front of each site that felt
    /// something (within d_max). Pockets no felt site sees first are dropped.
    /// If none qualifies, the largest stays.
    pub supported_only: bool,
    /// Points farther than this (m; 0 by default) outside the scan's enclosure
    /// are free. The enclosure is the convex hull of every site at every view
    /// and of each felt site's reach, site + d_max · normal: the scanner stands
    /// the sensor around the object, so with enough views the object lies
    /// within it. Without it, workspace corners that no half-ball reaches stay
    /// uncarved (a flat palm standing close to the object leaves them) and join
    /// the object's component. `None` keeps the whole workspace; so do views
    /// whose sites span no volume.
    pub enclosure: Option<f64>,
    /// A zero reading all of whose graph neighbours felt something is taken
    /// for a dead channel and carves nothing ([`SensingManifold::certified_free`];
    /// the refinement distrusts a zero already when half of them felt, which
    /// would leave the silhouette's zeros uncarved here). Off by default: on
    /// clean fields every zero is true. On a sensor with dead channels each of
    /// them would otherwise carve a half-ball out of the object in every view
    /// that has it in front of the object.
    pub dead_channels: bool,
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
            enclosure: Some(0.0),
            dead_channels: false,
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

impl Carve {
    /// Its object-frame bounding box.
    fn bounds(&self) -> (DVec3, DVec3) {
        match self {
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
        }
    }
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
    if !(0.0..d_max).contains(&opts.margin) {
        return Err(format!(
            "the carving margin {} m must be at least 0 and below the scans' d_max ({d_max} m)",
            opts.margin
        ));
    }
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
    carve_hull(sensor, poses, fields, opts, true)
}

/// [`proximity_hull`], with each carve visited only where it can matter
/// (`bounded`) or at every lattice point (the brute force); see [`carve_field`].
fn carve_hull(
    sensor: &SensingManifold,
    poses: &[Pose],
    fields: &[Vec<f32>],
    opts: &HullOptions,
    bounded: bool,
) -> TriMesh {
    let res = opts.resolution.max(2);
    let half = 0.5 * opts.workspace;
    let grid = Grid::cube(DVec3::ZERO, half, res);
    let mut carves = Vec::new();
    let mut bodies = Vec::new();
    let neighbours = if opts.dead_channels {
        sensor.neighbours()
    } else {
        Vec::new()
    };
    for (pose, field) in poses.iter().zip(fields) {
        let free: Vec<bool> = if opts.dead_channels {
            certified_free_among(&neighbours, field, |g| g <= opts.zero, 1.0)
        } else {
            field.iter().map(|&g| g <= opts.zero).collect()
        };
        for j in (0..free.len()).filter(|&j| free[j]) {
            carves.push(Carve::HalfBall {
                centre: pose.apply(sensor.sites[j]),
                normal: pose.apply_vector(sensor.normal(j)),
                radius: opts.d_max - opts.margin,
            });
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
    let mut values = carve_field(&grid, &carves, bvh.as_ref(), opts, bounded);
    // Sites that felt something, as (position, normal) in the object frame.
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
    if let Some(grow) = opts.enclosure {
        let points: Vec<DVec3> = poses
            .iter()
            .flat_map(|pose| sensor.sites.iter().map(|s| pose.apply(*s)))
            .chain(felt.iter().map(|(x, n)| *x + *n * opts.d_max))
            .collect();
        if let Some(planes) = enclosure_planes(&points) {
            // Unbounded, every point; bounded, only where nothing carved by
            // the reach (elsewhere the value stays positive, so no crossing
            // edge changes: the same argument as in `carve_field`).
            let skip = if bounded {
                1.5 * grid.cell
            } else {
                f64::INFINITY
            };
            crop_to_enclosure(&grid, &mut values, &planes, grow, skip);
        }
    }
    let mut mesh = marching_cubes(&grid, &values);
    if opts.supported_only {
        keep_supported(&mut mesh, &felt, opts.d_max);
    }
    mesh
}

/// The outward face planes (unit normal n, offset d: n · p ≤ d inside) of the
/// convex hull of `points` (parry3d's quickhull), or None where they span no
/// volume (a single view of a flat palm).
fn enclosure_planes(points: &[DVec3]) -> Option<Vec<(DVec3, f64)>> {
    if points.len() < 4 {
        return None;
    }
    let pts: Vec<parry3d::math::Point<f32>> = points
        .iter()
        .map(|p| parry3d::math::Point::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let (v, f) = parry3d::transformation::try_convex_hull(&pts).ok()?;
    let v: Vec<DVec3> = v
        .iter()
        .map(|p| DVec3::new(p.x as f64, p.y as f64, p.z as f64))
        .collect();
    if v.len() < 4 {
        return None;
    }
    let centroid = v.iter().copied().sum::<DVec3>() / v.len() as f64;
    let planes: Vec<(DVec3, f64)> = f
        .iter()
        .filter_map(|t| {
            let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
            let mut n = (b - a).cross(c - a).try_normalize()?;
            if n.dot(centroid - a) > 0.0 {
                n = -n;
            }
            Some((n, n.dot(a)))
        })
        .collect();
    // A flat set: the centroid lies on every plane.
    let depth = planes
        .iter()
        .map(|(n, d)| d - n.dot(centroid))
        .fold(f64::INFINITY, f64::min);
    (planes.len() >= 4 && depth > 1e-6).then_some(planes)
}

/// F(p) ← max(F(p), H(p) − grow), where H is the largest distance above the
/// enclosure's face planes (1-Lipschitz, positive exactly outside it), at the
/// lattice points where F < `skip`.
fn crop_to_enclosure(grid: &Grid, f: &mut [f64], planes: &[(DVec3, f64)], grow: f64, skip: f64) {
    let n = grid.dims[0] + 1;
    f.par_chunks_mut(n * n).enumerate().for_each(|(k, slab)| {
        for (ij, v) in slab.iter_mut().enumerate() {
            if *v >= skip {
                continue;
            }
            let p = grid.point(ij % n, ij / n, k);
            let h = planes
                .iter()
                .map(|(nrm, d)| nrm.dot(p) - d)
                .fold(f64::NEG_INFINITY, f64::max);
            *v = v.max(h - grow);
        }
    });
}

/// F(p) on the lattice of `grid`: the deepest carve at p (positive = free),
/// negative = the hull; outside the workspace is free (the box's L∞ signed
/// distance). A body is tested only where nothing carved yet.
///
/// With `bounded`, each carve is visited only where its depth can exceed
/// −1.5 voxels: a half-ball on the lattice points of each row within 1.5 voxels
/// of it, a body where its surface is within 1.5 voxels or the point is inside
/// it (along a row, a point farther than that lies on the same side as the one
/// before). That is about a quarter of the points of the bounding boxes, and it
/// leaves the mesh exactly as visiting every carve at every point would: each
/// depth is 1-Lipschitz, so at both ends of an edge the surface crosses, the
/// deepest carve is deeper than −1 voxel there and is visited; elsewhere F only
/// becomes more negative, which keeps its sign. A unit test checks the two bit
/// for bit.
fn carve_field(
    grid: &Grid,
    carves: &[Carve],
    bvh: Option<&MeshBvh>,
    opts: &HullOptions,
    bounded: bool,
) -> Vec<f64> {
    let res = grid.dims[0];
    let n = res + 1;
    let half = 0.5 * opts.workspace;
    let reach = 1.5 * grid.cell;
    let index = |x: f64| ((x + half) / grid.cell).floor();
    // The lattice range [i0, i1] of an interval, one point wider on each side.
    let span = |a: f64, b: f64| {
        let i0 = (index(a) - 1.0).clamp(0.0, res as f64) as usize;
        let i1 = (index(b) + 2.0).clamp(0.0, res as f64) as usize;
        (i0, i1)
    };
    // Object-frame bounds of each carve, grown by the reach.
    let bounds: Vec<(DVec3, DVec3)> = carves
        .iter()
        .map(|c| {
            let (lo, hi) = c.bounds();
            (lo - DVec3::splat(reach), hi + DVec3::splat(reach))
        })
        .collect();
    // Slabs of constant z in parallel: each writes only its own values.
    let slabs: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|k| {
            let z = grid.point(0, 0, k).z;
            let mut f: Vec<f64> = (0..n * n)
                .map(|ij| {
                    let p = grid.point(ij % n, ij / n, k);
                    p.abs().max_element() - half
                })
                .collect();
            for (c, (lo, hi)) in carves.iter().zip(&bounds) {
                let ((i0, i1), (j0, j1)) = if bounded {
                    if z < lo.z || z > hi.z {
                        continue;
                    }
                    (span(lo.x, hi.x), span(lo.y, hi.y))
                } else {
                    ((0, res), (0, res))
                };
                for jj in j0..=j1 {
                    let row = &mut f[n * jj..n * (jj + 1)];
                    let y = grid.point(0, jj, k).y;
                    match c {
                        Carve::HalfBall {
                            centre,
                            normal,
                            radius,
                        } => {
                            let (a, b) = if bounded {
                                let r = radius + reach;
                                match half_ball_row(*centre, *normal, r, opts.margin - reach, y, z)
                                {
                                    Some((x0, x1)) => {
                                        let (a, b) = span(x0, x1);
                                        (a.max(i0), b.min(i1))
                                    }
                                    None => continue,
                                }
                            } else {
                                (i0, i1)
                            };
                            for (ii, v) in row.iter_mut().enumerate().take(b + 1).skip(a) {
                                let d = grid.point(ii, jj, k) - *centre;
                                let depth = (radius - d.length()).min(d.dot(*normal) - opts.margin);
                                if depth > *v {
                                    *v = depth;
                                }
                            }
                        }
                        Carve::Body { to_sensor, .. } => {
                            let Some(body) = bvh else { continue };
                            // Whether the point before lay farther than the
                            // reach from the surface, and on which side.
                            let mut far: Option<bool> = None;
                            for (ii, v) in row.iter_mut().enumerate().take(i1 + 1).skip(i0) {
                                if *v > 0.0 {
                                    far = None;
                                    continue;
                                }
                                let q = to_sensor.apply(grid.point(ii, jj, k));
                                if !bounded {
                                    *v = v.max(-body.signed_distance(q));
                                    continue;
                                }
                                match body.closest_point_within(q, reach) {
                                    Some(cp) => {
                                        far = None;
                                        let depth = if body.contains(q) {
                                            cp.distance
                                        } else {
                                            -cp.distance
                                        };
                                        *v = v.max(depth);
                                    }
                                    None => {
                                        let inside = far.unwrap_or_else(|| body.contains(q));
                                        far = Some(inside);
                                        if inside {
                                            *v = v.max(body.distance(q));
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
            f
        })
        .collect();
    slabs.concat()
}

/// The x-interval of the row (·, y, z) inside the ball |p − c| ≤ r and the
/// half-space (p − c) · n ≥ m, or None if the row misses them.
fn half_ball_row(c: DVec3, n: DVec3, r: f64, m: f64, y: f64, z: f64) -> Option<(f64, f64)> {
    let (dy, dz) = (y - c.y, z - c.z);
    let rem = r * r - dy * dy - dz * dz;
    if rem < 0.0 {
        return None;
    }
    let w = rem.sqrt();
    let (mut x0, mut x1) = (c.x - w, c.x + w);
    // (x − c.x) n.x ≥ t along the row.
    let t = m - dy * n.y - dz * n.z;
    if n.x.abs() < 1e-3 {
        // Nearly parallel to the row: x cannot matter by more than |n.x| r.
        if t > n.x.abs() * r {
            return None;
        }
    } else if n.x > 0.0 {
        x0 = x0.max(c.x + t / n.x);
    } else {
        x1 = x1.min(c.x + t / n.x);
    }
    (x0 <= x1).then_some((x0, x1))
}

/// Keeps the components that explain a felt site (position, normal): the
/// hull's vertex nearest to the site, in front of it and within d_max, is where
/// the hull puts the surface that site felt. A piece no felt site sees first
/// (an uncarved pocket behind the object or beside the sensor) is dropped. If
/// none qualifies, the largest component stays.
fn keep_supported(mesh: &mut TriMesh, felt: &[(DVec3, DVec3)], d_max: f64) {
    let (labels, n) = mesh.components();
    if n <= 1 {
        return;
    }
    let mut vertex_label = vec![u32::MAX; mesh.vertices.len()];
    for (f, &l) in mesh.faces.iter().zip(&labels) {
        for &v in f {
            vertex_label[v as usize] = l;
        }
    }
    let points: Vec<[f64; 3]> = mesh.vertices.iter().map(|p| p.to_array()).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&points);
    let seen: Vec<u32> = felt
        .par_iter()
        .filter_map(|(x, nrm)| {
            tree.within_unsorted::<SquaredEuclidean>(&x.to_array(), d_max * d_max)
                .into_iter()
                .filter(|nb| (mesh.vertices[nb.item as usize] - *x).dot(*nrm) >= 0.0)
                // The nearest; ties go to the lower index, so any order of the
                // query's results gives the same component.
                .min_by(|a, b| a.distance.total_cmp(&b.distance).then(a.item.cmp(&b.item)))
                .map(|nb| vertex_label[nb.item as usize])
        })
        .collect();
    let mut keep = vec![false; n];
    for l in seen {
        keep[l as usize] = true;
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::response::{GeometricPrior, GeometricPriorConfig, Scene};
    use crate::scanner::{object_key, ScanConfig, Scanner};
    use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};

    /// Visiting each carve only where it can matter gives the same mesh, bit
    /// for bit, as visiting every carve at every lattice point.
    #[test]
    fn bounded_carving_is_the_brute_force_bit_for_bit() {
        for (name, f, seed, views, res) in [
            ("hemisphere", Family::Box, 1, 24, 40),
            ("palm", Family::Torus, 2, 16, 48),
            ("elbow", Family::Branched, 3, 12, 36),
        ] {
            let sensor = SensingManifold::load(name).unwrap().0;
            let gp = GeometricPrior::new(GeometricPriorConfig::default());
            let scanner = Scanner::new(&gp, &sensor, ScanConfig::default());
            let mesh = generate(
                f,
                seed,
                &ProceduralOptions {
                    resolution: 32,
                    ..Default::default()
                },
            );
            let scene = Scene::new(mesh.clone());
            let v = scanner.scan(&scene, 0, object_key(&mesh), views).unwrap();
            let poses: Vec<_> = v.iter().map(|v| v.pose).collect();
            let fields: Vec<_> = v.iter().map(|v| v.field.clone()).collect();
            let opts = HullOptions {
                resolution: res,
                supported_only: false,
                ..Default::default()
            };
            let fast = carve_hull(&sensor, &poses, &fields, &opts, true);
            let brute = carve_hull(&sensor, &poses, &fields, &opts, false);
            assert!(!brute.faces.is_empty(), "{name}: empty hull");
            assert_eq!(fast.faces, brute.faces, "{name}");
            assert_eq!(fast.vertices, brute.vertices, "{name}");
        }
    }

    /// A felt site keeps the piece it sees first, not every piece within d_max.
    #[test]
    fn support_is_the_piece_nearest_in_front_of_a_felt_site() {
        let cube = |c: DVec3, h: f64| TriMesh::cuboid(c - DVec3::splat(h), c + DVec3::splat(h));
        let (near, far) = (DVec3::new(0.0, 0.0, 0.01), DVec3::new(0.0, 0.0, 0.025));
        let mut mesh = cube(near, 0.002);
        mesh.append(&cube(far, 0.002));
        // A third piece behind the site: within d_max, but not in front.
        mesh.append(&cube(DVec3::new(0.0, 0.0, -0.01), 0.002));
        let site = (DVec3::ZERO, DVec3::Z);
        let mut kept = mesh.clone();
        keep_supported(&mut kept, &[site], 0.03);
        assert_eq!(kept.components().1, 1);
        assert!((kept.bbox().center() - near).length() < 1e-9);
        // Nothing felt in front: the largest piece stays.
        let mut kept = mesh.clone();
        keep_supported(&mut kept, &[(DVec3::ZERO, DVec3::X)], 0.001);
        assert_eq!(kept.components().1, 1);
    }

    #[test]
    fn a_half_ball_row_holds_every_point_inside() {
        let c = DVec3::new(0.01, -0.02, 0.005);
        let mut rng = 12345u64;
        let mut next = || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (rng >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        // Every fourth normal is (nearly) parallel to the rows' planes.
        for it in 0..400 {
            let scale = [1.0, 2e-3, 5e-4, 0.0][it % 4];
            let n = DVec3::new(scale * next(), next(), next()).normalize();
            let (r, m) = (0.03, 0.001 * next());
            let (y, z) = (c.y + 0.035 * next(), c.z + 0.035 * next());
            let row = half_ball_row(c, n, r, m, y, z);
            for i in 0..200 {
                let x = c.x - 0.04 + 0.0004 * i as f64;
                let d = DVec3::new(x, y, z) - c;
                let inside = d.length() <= r && d.dot(n) >= m;
                if inside {
                    let (x0, x1) = row.unwrap_or_else(|| panic!("{n:?} {y} {z}: missed x = {x}"));
                    assert!(
                        x0 - 1e-12 <= x && x <= x1 + 1e-12,
                        "{x} outside [{x0}, {x1}]"
                    );
                }
            }
        }
    }
}
