//! Fields from electrostatics (crates/physics, docs/physics.md) at given poses: each
//! site's mutual capacitance C̃_j with the object, its no-object baseline C0_j, and
//! the normalised field C_j = |C̃_j − C0_j| / C0_j (clamped to 1). With a
//! [`Readout`] (the bench-sensor stand-in) the fields are its readings' instead.
//!
//! The poses come from elsewhere, usually the valid-view scanner on the geometric
//! prior: physics decides what the sensor reads, not where it may go.

use proximity3d_geometry::TriMesh;
use proximity3d_physics::conductor::Conductor;
use proximity3d_physics::electrodes::{layout, ElectrodeSettings};
use proximity3d_physics::panelize::to_budget;
use proximity3d_physics::response::ObjectCase;
use proximity3d_physics::view::{ObjectSystem, SensorSystem};
use proximity3d_physics::PhysicsError;
use proximity3d_sensor::{Pose, SensingManifold};
use serde::{Deserialize, Serialize};

use crate::readout::{Channels, Readout};
use crate::scan_set::RawCapacitance;

/// The solver's name and version, recorded with every physics field.
pub const SOLVER: &str = "proximity3d-physics collocation-bem 1";

/// The physics settings (`--physics FILE.toml`), recorded in scans and datasets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// The electrodes' geometry and mesh.
    pub electrodes: ElectrodeSettings,
    /// Panels the object is decimated to.
    pub object_panels: usize,
    /// Grounded or floating.
    pub object: ObjectCase,
    /// Relative permittivity of the medium.
    pub eps_r: f64,
    /// A readout's non-idealities: with them (and the electrodes' fabrication
    /// spread) the fields are the bench-sensor stand-in's, not physics'.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub readout: Option<Readout>,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            electrodes: ElectrodeSettings::default(),
            object_panels: 2000,
            object: ObjectCase::Grounded,
            eps_r: 1.0,
            readout: None,
        }
    }
}

impl PhysicsConfig {
    /// Refuses settings out of their ranges, naming the setting.
    pub fn validate(&self) -> Result<(), PhysicsError> {
        self.electrodes.validate()?;
        if self.object_panels < proximity3d_physics::panelize::MIN_PANELS {
            return Err(PhysicsError::Setting {
                name: "object_panels",
                value: self.object_panels.to_string(),
                reason: format!(
                    "at least {} panels are needed for a closed object",
                    proximity3d_physics::panelize::MIN_PANELS
                ),
            });
        }
        if !(self.eps_r.is_finite() && self.eps_r >= 1.0) {
            return Err(PhysicsError::Setting {
                name: "eps_r",
                value: self.eps_r.to_string(),
                reason: "the relative permittivity must be finite and ≥ 1".into(),
            });
        }
        if let Some(r) = &self.readout {
            r.validate().map_err(|e| PhysicsError::Setting {
                name: e.name,
                value: e.value,
                reason: e.reason.into(),
            })?;
        }
        Ok(())
    }

    /// The bench-sensor stand-in's settings (docs/surrogate.md): the default
    /// physics with the object floating, the strips' widths ±10 % and their
    /// placement ±0.05 site pitches, and [`Readout::default`].
    pub fn bench_stand_in() -> Self {
        PhysicsConfig {
            electrodes: ElectrodeSettings {
                width_jitter: 0.1,
                spacing_jitter: 0.05,
                jitter_seed: 1,
                ..ElectrodeSettings::default()
            },
            object: ObjectCase::Floating,
            readout: Some(Readout {
                seed: 1,
                ..Readout::default()
            }),
            ..PhysicsConfig::default()
        }
    }

    /// The response model its fields are: `bench-stand-in` with a readout or a
    /// fabrication spread, else `physics`.
    pub fn response_name(&self) -> &'static str {
        let e = &self.electrodes;
        if self.readout.is_some() || e.width_jitter > 0.0 || e.spacing_jitter > 0.0 {
            STAND_IN
        } else {
            "physics"
        }
    }
}

/// The response model name of physics with fabrication and readout
/// non-idealities: a stand-in for a bench sensor's measured fields, never
/// measured itself.
pub const STAND_IN: &str = "bench-stand-in";

/// A sensor's electrostatic model: its electrodes factored once, and its baseline.
pub struct PhysicsModel {
    /// The settings.
    pub config: PhysicsConfig,
    system: SensorSystem,
    readout: Option<Channels>,
}

/// One object's physics fields.
#[derive(Debug, Clone)]
pub struct PhysicsFields {
    /// C_j per view, in proximity units.
    pub fields: Vec<Vec<f32>>,
    /// C̃ and C0.
    pub raw: RawCapacitance,
    /// GMRES iterations per view.
    pub iterations: Vec<usize>,
    /// Panels of the decimated object.
    pub object_panels: usize,
}

impl PhysicsModel {
    /// The model of `sensor` (a grid manifold) with `config`.
    pub fn new(sensor: &SensingManifold, config: PhysicsConfig) -> Result<Self, PhysicsError> {
        config.validate()?;
        let electrodes = layout(sensor, &config.electrodes)?;
        let system = SensorSystem::new(electrodes, config.eps_r)?;
        let readout = match config.readout {
            None => None,
            Some(r) => {
                let e = &config.electrodes;
                let nominal = if e.width_jitter > 0.0 || e.spacing_jitter > 0.0 {
                    let designed = ElectrodeSettings {
                        width_jitter: 0.0,
                        spacing_jitter: 0.0,
                        ..*e
                    };
                    SensorSystem::new(layout(sensor, &designed)?, config.eps_r)?.baseline
                } else {
                    system.baseline.clone()
                };
                let channels =
                    Channels::new(r, sensor.neighbours(), system.baseline.clone(), nominal)
                        .map_err(|e| PhysicsError::Setting {
                            name: e.name,
                            value: e.value,
                            reason: e.reason.into(),
                        })?;
                Some(channels)
            }
        };
        Ok(PhysicsModel {
            config,
            system,
            readout,
        })
    }

    /// C0_j, each site's capacitance with no object (F).
    pub fn baseline(&self) -> &[f64] {
        &self.system.baseline
    }

    /// Electrode panels.
    pub fn electrode_panels(&self) -> usize {
        self.system.panels()
    }

    /// The fields of `mesh` (object frame, metres, closed) at `poses`; `on_view`
    /// is called after each view (for progress). With a readout, its noise is
    /// drawn from `key` (the object's seed) and the raw capacitances are its
    /// readings and baseline capture.
    pub fn fields(
        &self,
        mesh: &TriMesh,
        poses: &[Pose],
        key: u64,
        on_view: &dyn Fn(),
    ) -> Result<PhysicsFields, PhysicsError> {
        let mesh = to_budget(mesh, self.config.object_panels)?;
        let object = ObjectSystem::new(&Conductor::closed("object", mesh, 0)?)?;
        let c0 = &self.system.baseline;
        let (mut fields, mut capacitance, mut iterations) = (Vec::new(), Vec::new(), Vec::new());
        for pose in poses {
            // p_s = R̄ᵀ (p_o − b): the object into the sensor frame.
            let r = pose.rotation.transpose();
            let v = self
                .system
                .view(&object, r, -(r * pose.translation), self.config.object)
                .map_err(|e| match e {
                    PhysicsError::Singular { reason } => PhysicsError::Singular {
                        reason: format!("view {}: {reason}", fields.len()),
                    },
                    e => e,
                })?;
            fields.push(
                v.sites
                    .iter()
                    .zip(c0)
                    .map(|(c, c0)| ((c - c0).abs() / c0).min(1.0) as f32)
                    .collect(),
            );
            capacitance.push(v.sites);
            iterations.push(v.iterations);
            on_view();
        }
        let raw = match &self.readout {
            None => RawCapacitance {
                capacitance,
                baseline: c0.clone(),
            },
            Some(channels) => {
                let r = channels.read(&capacitance, key);
                fields = r.fields;
                RawCapacitance {
                    capacitance: r.readings,
                    baseline: r.baseline,
                }
            }
        };
        Ok(PhysicsFields {
            fields,
            raw,
            iterations,
            object_panels: object.panels(),
        })
    }
}
