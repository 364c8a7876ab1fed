//! Seeded procedural closed meshes from many shape families: the built-in data
//! source that needs no files. Each shape is a signed distance tree
//! ([`crate::sdf::Sdf`]) meshed by sparse marching cubes, so every result is
//! watertight and outward-wound.

use std::f64::consts::PI;

use glam::{DMat3, DQuat, DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::isosurface::{extract_sparse, Grid, SparseOptions};
use crate::mesh::TriMesh;
use crate::sdf::Sdf;

/// The shape families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// A sphere.
    Sphere,
    /// A box.
    Box,
    /// A box with rounded edges.
    RoundedBox,
    /// A capped cylinder.
    Cylinder,
    /// A capped cone or frustum.
    Cone,
    /// A capsule.
    Capsule,
    /// A torus.
    Torus,
    /// A tube (a ring with height).
    Ring,
    /// A superquadric.
    Superquadric,
    /// An extruded polygon (a star or an irregular outline).
    Extrusion,
    /// Overlapping primitives united.
    Union,
    /// Primitives combined by difference and union (a block with through holes, ...).
    Composition,
    /// A trunk with capsule branches.
    Branched,
    /// A concave shape: an L-bracket, a crescent, a U-channel or a cup.
    Concave,
    /// A thin part: a plate with a raised rim, a thin-walled bowl, or fins on a base.
    ThinPart,
}

impl Family {
    /// Every family, in index order.
    pub const ALL: [Family; 15] = [
        Family::Sphere,
        Family::Box,
        Family::RoundedBox,
        Family::Cylinder,
        Family::Cone,
        Family::Capsule,
        Family::Torus,
        Family::Ring,
        Family::Superquadric,
        Family::Extrusion,
        Family::Union,
        Family::Composition,
        Family::Branched,
        Family::Concave,
        Family::ThinPart,
    ];

    /// The family's name on the command line and in ids.
    pub fn name(&self) -> &'static str {
        match self {
            Family::Sphere => "sphere",
            Family::Box => "box",
            Family::RoundedBox => "rounded_box",
            Family::Cylinder => "cylinder",
            Family::Cone => "cone",
            Family::Capsule => "capsule",
            Family::Torus => "torus",
            Family::Ring => "ring",
            Family::Superquadric => "superquadric",
            Family::Extrusion => "extrusion",
            Family::Union => "union",
            Family::Composition => "composition",
            Family::Branched => "branched",
            Family::Concave => "concave",
            Family::ThinPart => "thin_part",
        }
    }

    /// The family a seed picks when none is asked for; cycles so that any
    /// `n` consecutive seeds cover the families evenly.
    pub fn for_index(i: u64) -> Family {
        Family::ALL[(i % Family::ALL.len() as u64) as usize]
    }
}

impl std::str::FromStr for Family {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Family::ALL
            .iter()
            .copied()
            .find(|f| f.name() == s || f.name().replace('_', "-") == s)
            .ok_or_else(|| {
                let names: Vec<_> = Family::ALL.iter().map(|f| f.name()).collect();
                format!("unknown shape family '{s}' (one of: {})", names.join(", "))
            })
    }
}

/// How shapes are meshed and sized.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ProceduralOptions {
    /// Marching-cubes cells along the longest side.
    pub resolution: usize,
    /// Longest side of the result, in metres (ARCHITECTURE.md §2).
    pub size: f64,
    /// Apply a random rotation drawn from the seed.
    pub rotate: bool,
}

impl Default for ProceduralOptions {
    fn default() -> Self {
        ProceduralOptions {
            resolution: 96,
            size: 0.10,
            rotate: true,
        }
    }
}

/// Thinnest wall any family makes, relative to a longest side of about 1.
pub const MIN_THICKNESS: f64 = 0.045;

fn rng_for(family: Family, seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(family as u64 + 1)))
}

fn u(r: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * r.random::<f64>()
}

/// A uniformly random rotation (Shoemake's method).
pub fn random_rotation(r: &mut impl Rng) -> DMat3 {
    let (u1, u2, u3): (f64, f64, f64) = (r.random(), r.random(), r.random());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let q = DQuat::from_xyzw(
        a * (2.0 * PI * u2).sin(),
        a * (2.0 * PI * u2).cos(),
        b * (2.0 * PI * u3).sin(),
        b * (2.0 * PI * u3).cos(),
    );
    DMat3::from_quat(q.normalize())
}

fn half3(r: &mut ChaCha8Rng, lo: f64, hi: f64) -> DVec3 {
    DVec3::new(u(r, lo, hi), u(r, lo, hi), u(r, lo, hi))
}

/// One of the simple solids, of size about `s`, for the composite families.
fn simple_part(r: &mut ChaCha8Rng, s: f64) -> Sdf {
    match r.random_range(0..4) {
        0 => Sdf::Sphere {
            r: u(r, 0.6, 1.0) * s,
        },
        1 => Sdf::Cuboid {
            h: half3(r, 0.5 * s, s),
        },
        2 => Sdf::Cylinder {
            r: u(r, 0.5, 1.0) * s,
            h: u(r, 0.5, 1.2) * s,
        },
        _ => {
            let l = u(r, 0.3, 1.0) * s;
            Sdf::Capsule {
                a: DVec3::new(0.0, 0.0, -l),
                b: DVec3::new(0.0, 0.0, l),
                r: u(r, 0.5, 0.8) * s,
            }
        }
    }
}

/// The signed distance tree of a family member (longest side about 1, before rotation).
pub fn shape_sdf(family: Family, seed: u64) -> Sdf {
    let r = &mut rng_for(family, seed);
    match family {
        Family::Sphere => Sdf::Sphere { r: 0.5 },
        Family::Box => Sdf::Cuboid {
            h: half3(r, 0.15, 0.5),
        },
        Family::RoundedBox => {
            let h = half3(r, 0.15, 0.5);
            Sdf::RoundBox {
                h,
                r: u(r, 0.15, 0.6) * h.min_element(),
            }
        }
        Family::Cylinder => Sdf::Cylinder {
            r: u(r, 0.15, 0.5),
            h: u(r, 0.15, 0.5),
        },
        Family::Cone => {
            let r0 = u(r, 0.2, 0.5);
            Sdf::Cone {
                r0,
                r1: u(r, 0.05, 0.6) * r0,
                h: u(r, 0.2, 0.5),
            }
        }
        Family::Capsule => {
            let l = u(r, 0.1, 0.35);
            Sdf::Capsule {
                a: DVec3::new(0.0, 0.0, -l),
                b: DVec3::new(0.0, 0.0, l),
                r: u(r, 0.1, 0.25),
            }
        }
        Family::Torus => {
            let big = u(r, 0.3, 0.45);
            Sdf::Torus {
                big,
                small: u(r, 0.15, 0.5) * big,
            }
        }
        Family::Ring => {
            let outer = u(r, 0.3, 0.5);
            Sdf::Ring {
                outer,
                inner: outer - u(r, MIN_THICKNESS * 1.5, 0.5 * outer),
                h: u(r, 0.05, 0.4),
            }
        }
        Family::Superquadric => Sdf::Superquadric {
            h: half3(r, 0.25, 0.5),
            e1: u(r, 0.3, 1.6),
            e2: u(r, 0.3, 1.6),
        },
        Family::Extrusion => {
            let k = r.random_range(3..9usize);
            let star = r.random_bool(0.5);
            let inner = u(r, 0.4, 0.8);
            let n = if star { 2 * k } else { k.max(5) };
            let polygon = (0..n)
                .map(|i| {
                    let a = 2.0 * PI * i as f64 / n as f64;
                    let rad = if star {
                        if i % 2 == 0 {
                            0.5
                        } else {
                            0.5 * inner
                        }
                    } else {
                        0.5 * u(r, 0.6, 1.0)
                    };
                    DVec2::new(rad * a.cos(), rad * a.sin())
                })
                .collect();
            Sdf::Extrusion {
                polygon,
                h: u(r, 0.06, 0.4),
            }
        }
        Family::Union => {
            let n = r.random_range(2..5);
            // Centres within 0.1 of the origin, parts at least 0.15 thick: they overlap.
            Sdf::Union(
                (0..n)
                    .map(|_| {
                        let c = DVec3::new(u(r, -1.0, 1.0), u(r, -1.0, 1.0), u(r, -1.0, 1.0))
                            .clamp_length_max(1.0)
                            * 0.1;
                        let rot = random_rotation(r);
                        let s = u(r, 0.2, 0.35);
                        simple_part(r, s).at(rot, c)
                    })
                    .collect(),
            )
        }
        Family::Composition => match r.random_range(0..3) {
            0 => {
                // A block with through holes.
                let h = DVec3::new(u(r, 0.3, 0.5), u(r, 0.3, 0.5), u(r, 0.12, 0.3));
                let holes = (0..r.random_range(1..4))
                    .map(|_| {
                        let c = DVec3::new(u(r, -0.5, 0.5) * h.x, u(r, -0.5, 0.5) * h.y, 0.0);
                        Sdf::Cylinder {
                            r: u(r, 0.06, 0.3) * h.x.min(h.y),
                            h: 1.0,
                        }
                        .at(DMat3::IDENTITY, c)
                    })
                    .collect();
                Sdf::Cuboid { h }.minus(Sdf::Union(holes))
            }
            1 => Sdf::Intersection {
                a: Box::new(Sdf::Sphere { r: u(r, 0.45, 0.6) }),
                b: Box::new(Sdf::Cuboid {
                    h: half3(r, 0.3, 0.45),
                }),
            },
            _ => {
                let ra = random_rotation(r);
                let rb = random_rotation(r);
                Sdf::SmoothUnion {
                    a: Box::new(simple_part(r, 0.3).at(ra, DVec3::new(-0.12, 0.0, 0.0))),
                    b: Box::new(simple_part(r, 0.3).at(rb, DVec3::new(0.12, 0.0, 0.0))),
                    k: u(r, 0.03, 0.12),
                }
            }
        },
        Family::Branched => {
            let mut parts = Vec::new();
            let trunk_r = u(r, 0.05, 0.1);
            let (a, b) = (DVec3::new(0.0, 0.0, -0.45), DVec3::new(0.0, 0.0, 0.45));
            parts.push(Sdf::Capsule { a, b, r: trunk_r });
            for _ in 0..r.random_range(2..6) {
                let start = a.lerp(b, u(r, 0.2, 0.9));
                let dir = DVec3::new(u(r, -1.0, 1.0), u(r, -1.0, 1.0), u(r, -0.2, 1.0))
                    .normalize_or(DVec3::X);
                let end = start + dir * u(r, 0.2, 0.4);
                let br = u(r, 0.6, 0.9) * trunk_r;
                parts.push(Sdf::Capsule {
                    a: start,
                    b: end,
                    r: br.max(MIN_THICKNESS / 2.0),
                });
                if r.random_bool(0.5) {
                    let d2 = (dir + DVec3::new(u(r, -0.8, 0.8), u(r, -0.8, 0.8), u(r, 0.0, 0.8)))
                        .normalize_or(DVec3::Z);
                    parts.push(Sdf::Capsule {
                        a: end,
                        b: end + d2 * u(r, 0.1, 0.25),
                        r: (0.8 * br).max(MIN_THICKNESS / 2.0),
                    });
                }
            }
            Sdf::Union(parts)
        }
        Family::Concave => match r.random_range(0..4) {
            0 => {
                // An L-bracket.
                let t = u(r, 0.08, 0.2);
                Sdf::Union(vec![
                    Sdf::Cuboid {
                        h: DVec3::new(0.5, t, 0.3),
                    }
                    .at(DMat3::IDENTITY, DVec3::new(0.0, -0.4, 0.0)),
                    Sdf::Cuboid {
                        h: DVec3::new(t, 0.45, 0.3),
                    }
                    .at(DMat3::IDENTITY, DVec3::new(-0.5 + t, 0.0, 0.0)),
                ])
            }
            1 => {
                // A crescent: a sphere bitten by another.
                let s = u(r, 0.4, 0.5);
                Sdf::Sphere { r: s }.minus(
                    Sdf::Sphere {
                        r: s * u(r, 0.7, 0.95),
                    }
                    .at(DMat3::IDENTITY, DVec3::new(s * u(r, 0.4, 0.7), 0.0, 0.0)),
                )
            }
            2 => {
                // A U-channel.
                let h = DVec3::new(u(r, 0.3, 0.5), u(r, 0.25, 0.4), u(r, 0.2, 0.5));
                let w = u(r, 0.1, 0.25);
                Sdf::Cuboid { h }.minus(
                    Sdf::Cuboid {
                        h: DVec3::new(h.x - w, h.y, h.z + 0.1),
                    }
                    .at(DMat3::IDENTITY, DVec3::new(0.0, w, 0.0)),
                )
            }
            _ => {
                // A cup: a cylinder hollowed from the top.
                let (rad, h) = (u(r, 0.25, 0.4), u(r, 0.3, 0.5));
                let wall = u(r, 0.06, 0.12);
                Sdf::Cylinder { r: rad, h }.minus(
                    Sdf::Cylinder { r: rad - wall, h }
                        .at(DMat3::IDENTITY, DVec3::new(0.0, 0.0, wall)),
                )
            }
        },
        Family::ThinPart => {
            let t = u(r, MIN_THICKNESS, 2.0 * MIN_THICKNESS);
            match r.random_range(0..3) {
                0 => {
                    // A plate with a raised rim.
                    let rad = u(r, 0.4, 0.5);
                    Sdf::Union(vec![
                        Sdf::Cylinder { r: rad, h: t / 2.0 },
                        Sdf::Ring {
                            outer: rad,
                            inner: rad - t,
                            h: u(r, 0.04, 0.1),
                        }
                        .at(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.03)),
                    ])
                }
                1 => {
                    // A thin-walled bowl: a spherical shell cut at a height.
                    let rad = 0.5;
                    Sdf::Intersection {
                        a: Box::new(Sdf::Shell {
                            inner: Box::new(Sdf::Sphere { r: rad - t / 2.0 }),
                            t,
                        }),
                        b: Box::new(
                            Sdf::Cuboid {
                                h: DVec3::new(1.0, 1.0, 0.5 * u(r, 0.6, 1.6)),
                            }
                            .at(DMat3::IDENTITY, DVec3::new(0.0, 0.0, -0.5)),
                        ),
                    }
                }
                _ => {
                    // Thin fins on a base.
                    let n = r.random_range(2..6);
                    let mut parts = vec![Sdf::Cuboid {
                        h: DVec3::new(0.5, 0.3, 0.06),
                    }];
                    for i in 0..n {
                        let x = -0.45 + 0.9 * (i as f64 + 0.5) / n as f64;
                        parts.push(
                            Sdf::Cuboid {
                                h: DVec3::new(t / 2.0, 0.3, u(r, 0.15, 0.3)),
                            }
                            .at(DMat3::IDENTITY, DVec3::new(x, 0.0, 0.15)),
                        );
                    }
                    Sdf::Union(parts)
                }
            }
        }
    }
}

/// Meshes an SDF over its bounds at `resolution` cells along the longest side,
/// keeps the largest component, and scales it so the longest side is `size`.
pub fn mesh_sdf(sdf: &Sdf, resolution: usize, size: f64) -> TriMesh {
    let b = sdf.bounds();
    let ext = b.max_extent().max(1e-9);
    let cell = ext / resolution.max(4) as f64;
    let lo = b.min - DVec3::splat(2.0 * cell);
    let dims = (b.extent() / cell)
        .ceil()
        .to_array()
        .map(|d| d as usize + 4);
    let grid = Grid {
        origin: lo,
        cell,
        dims,
    };
    let opts = SparseOptions {
        block: 8,
        lipschitz: sdf.lipschitz(),
    };
    let (mut mesh, _) = extract_sparse(&|p: DVec3| sdf.eval(p), &grid, &opts);
    keep_largest_component(&mut mesh);
    if mesh.faces.is_empty() {
        return mesh;
    }
    let _ = mesh.normalize(size);
    mesh
}

/// Drops every connected component but the one with the most faces.
pub fn keep_largest_component(mesh: &mut TriMesh) {
    let (labels, n) = mesh.components();
    if n <= 1 {
        return;
    }
    let mut count = vec![0usize; n];
    for &l in &labels {
        count[l as usize] += 1;
    }
    let best = (0..n)
        .max_by_key(|&i| (count[i], std::cmp::Reverse(i)))
        .unwrap_or(0) as u32;
    let faces = mesh
        .faces
        .iter()
        .zip(&labels)
        .filter(|(_, &l)| l == best)
        .map(|(f, _)| *f)
        .collect();
    mesh.faces = faces;
    mesh.remove_unreferenced_vertices();
}

/// A closed, outward-wound mesh of `family`, the same for the same seed.
pub fn generate(family: Family, seed: u64, opts: &ProceduralOptions) -> TriMesh {
    let mut sdf = shape_sdf(family, seed);
    if opts.rotate {
        let mut r = rng_for(family, seed.wrapping_add(0x5EED));
        sdf = sdf.at(random_rotation(&mut r), DVec3::ZERO);
    }
    mesh_sdf(&sdf, opts.resolution, opts.size)
}

/// A hand-like shape (longest side about 1, before rotation): a rounded palm,
/// four fingers of varied length fanning slightly from its top edge and a thumb
/// from its side, joined with fillets. Not a family: no dataset cycles through
/// it, so it is never a training object, and figures can use it as one that no
/// model has seen.
pub fn hand_sdf(seed: u64) -> Sdf {
    let r = &mut ChaCha8Rng::seed_from_u64(seed ^ 0x4A4E_D5EE_D000_0001);
    let palm = Sdf::RoundBox {
        h: DVec3::new(0.2, 0.06, 0.22),
        r: 0.05,
    };
    let mut hand = palm;
    let finger_r = 0.04;
    for (k, x) in [-0.165, -0.055, 0.055, 0.165].into_iter().enumerate() {
        // The middle fingers longest, as on a hand, each varied by ±10 %.
        let len = [0.3, 0.36, 0.34, 0.26][k] * u(r, 0.9, 1.1);
        let spread: f64 = x + u(r, -0.02, 0.02);
        let base = DVec3::new(x, 0.0, 0.2);
        let dir = DVec3::new(spread.sin(), 0.0, spread.cos());
        let finger = Sdf::Capsule {
            a: base,
            b: base + dir * len,
            r: finger_r,
        };
        hand = Sdf::SmoothUnion {
            a: Box::new(hand),
            b: Box::new(finger),
            k: 0.03,
        };
    }
    let angle = u(r, 0.7, 1.0);
    let base = DVec3::new(-0.2, 0.0, -0.05);
    let thumb = Sdf::Capsule {
        a: base,
        b: base + DVec3::new(-angle.sin(), 0.0, angle.cos()) * 0.22,
        r: 0.05,
    };
    Sdf::SmoothUnion {
        a: Box::new(hand),
        b: Box::new(thumb),
        k: 0.03,
    }
}

/// The closed, outward-wound mesh of [`hand_sdf`], the same for the same seed.
pub fn generate_hand(seed: u64, opts: &ProceduralOptions) -> TriMesh {
    let mut sdf = hand_sdf(seed);
    if opts.rotate {
        let mut r = ChaCha8Rng::seed_from_u64(seed ^ 0x4A4E_D5EE_D000_0002);
        sdf = sdf.at(random_rotation(&mut r), DVec3::ZERO);
    }
    mesh_sdf(&sdf, opts.resolution, opts.size)
}

/// Wall thickness of the thin-walled shapes, relative to a longest side of about 1:
/// 1–3 mm at 0.10 m, as the plates, bowls and book holders of the corpus's val split.
pub const THIN_WALL: (f64, f64) = (0.01, 0.03);

/// Marching-cubes resolution that keeps the thinnest wall over √3 voxels, so its
/// inside is sampled in any orientation.
pub const THIN_WALL_RESOLUTION: usize = 224;

/// The marching-cubes resolution that keeps a wall of relative thickness `t_min`
/// over √3 voxels ([`THIN_WALL_RESOLUTION`] at least).
pub fn thin_wall_resolution(t_min: f64) -> usize {
    ((3f64.sqrt() / t_min).ceil() as usize).max(THIN_WALL_RESOLUTION)
}

/// A thin-walled shape of longest side about 1 with walls of [`THIN_WALL`]: a dish
/// or bowl (a spherical shell cut by a plane), a tray, a bent sheet (a book holder),
/// a thin-walled cup, or a flat card or disc. These are not [`Family`] members, so
/// the datasets built from the families are unchanged; the shape prior's training
/// adds them because the families' walls (at least [`MIN_THICKNESS`]) are 2–9 times
/// thicker than the sheets it has to keep.
pub fn thin_wall_sdf(seed: u64) -> Sdf {
    thin_wall_sdf_with(seed, THIN_WALL)
}

/// [`thin_wall_sdf`] with walls drawn from `thickness` (relative to a longest
/// side of about 1) instead of [`THIN_WALL`]; the same seed gives the same shape
/// with other walls.
pub fn thin_wall_sdf_with(seed: u64, thickness: (f64, f64)) -> Sdf {
    let r = &mut ChaCha8Rng::seed_from_u64(seed ^ 0x7417_3A11_5EED_0001);
    let t = u(r, thickness.0, thickness.1);
    match r.random_range(0..5) {
        0 => {
            // A dish (large radius) or a bowl (small): the cap of a spherical shell
            // whose rim has radius 0.5.
            let big = 0.55 * (2.0f64 / 0.55).powf(r.random::<f64>());
            let depth = big - (big * big - 0.25).sqrt();
            Sdf::Intersection {
                a: Box::new(Sdf::Shell {
                    inner: Box::new(Sdf::Sphere { r: big }),
                    t,
                }),
                b: Box::new(
                    Sdf::Cuboid {
                        h: DVec3::new(0.6, 0.6, 0.5 * (depth + t)),
                    }
                    .at(
                        DMat3::IDENTITY,
                        DVec3::new(0.0, 0.0, -big + 0.5 * (depth - t)),
                    ),
                ),
            }
        }
        1 => {
            // A tray: a floor and four walls of thickness t.
            let h = DVec3::new(0.5, u(r, 0.25, 0.5), u(r, 0.015, 0.08));
            Sdf::Cuboid { h }.minus(
                Sdf::Cuboid {
                    h: DVec3::new(h.x - t, h.y - t, h.z),
                }
                .at(DMat3::IDENTITY, DVec3::new(0.0, 0.0, t)),
            )
        }
        2 => {
            // A bent sheet: a base with one or two (tilted) uprights.
            let w = u(r, 0.12, 0.4);
            let mut parts = vec![Sdf::Cuboid {
                h: DVec3::new(0.5, w, 0.5 * t),
            }];
            for (i, x) in [-0.5 + 0.5 * t, 0.5 - 0.5 * t].into_iter().enumerate() {
                if i == 1 && r.random_bool(0.5) {
                    continue;
                }
                let height = u(r, 0.25, 0.8);
                let rot = DMat3::from_rotation_y(u(r, -0.35, 0.35));
                parts.push(
                    Sdf::Cuboid {
                        h: DVec3::new(0.5 * t, w, 0.5 * height),
                    }
                    .at(
                        rot,
                        DVec3::new(x, 0.0, 0.0) + rot * DVec3::new(0.0, 0.0, 0.5 * height),
                    ),
                );
            }
            Sdf::Union(parts)
        }
        3 => {
            // A thin-walled cup.
            let (rad, h) = (u(r, 0.2, 0.5), u(r, 0.2, 0.5));
            Sdf::Cylinder { r: rad, h }
                .minus(Sdf::Cylinder { r: rad - t, h }.at(DMat3::IDENTITY, DVec3::new(0.0, 0.0, t)))
        }
        _ => {
            if r.random_bool(0.5) {
                Sdf::Cuboid {
                    h: DVec3::new(0.5, u(r, 0.15, 0.5), 0.5 * t),
                }
            } else {
                Sdf::Cylinder { r: 0.5, h: 0.5 * t }
            }
        }
    }
}

/// A closed, outward-wound, randomly rotated thin-walled shape ([`thin_wall_sdf`]),
/// meshed at `opts.resolution` (use at least [`THIN_WALL_RESOLUTION`]).
pub fn generate_thin_wall(seed: u64, opts: &ProceduralOptions) -> TriMesh {
    generate_thin_wall_with(seed, THIN_WALL, opts)
}

/// [`generate_thin_wall`] with walls drawn from `thickness` (see
/// [`thin_wall_sdf_with`]); mesh at [`thin_wall_resolution`] of its minimum.
pub fn generate_thin_wall_with(
    seed: u64,
    thickness: (f64, f64),
    opts: &ProceduralOptions,
) -> TriMesh {
    let mut sdf = thin_wall_sdf_with(seed, thickness);
    if opts.rotate {
        let mut r = ChaCha8Rng::seed_from_u64(seed ^ 0x7417_3A11_5EED_0002);
        sdf = sdf.at(random_rotation(&mut r), DVec3::ZERO);
    }
    mesh_sdf(&sdf, opts.resolution, opts.size)
}

/// Shape number `index` of a seeded sequence that cycles through the families.
pub fn generate_nth(seed: u64, index: u64, opts: &ProceduralOptions) -> (Family, TriMesh) {
    let family = Family::for_index(index);
    let s = seed.wrapping_mul(0x2545_F491_4F6C_DD1D).wrapping_add(index);
    (family, generate(family, s, opts))
}
