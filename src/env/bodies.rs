//! What a 3D viewer needs to draw an env: its bodies, the primitive shapes fixed to each, and
//! where every body is at each step ([`Env::body_shapes`](super::Env::body_shapes),
//! [`Env::body_poses_in_world`](super::Env::body_poses_in_world)).
//!
//! The simulation reads both off its compiled MuJoCo model and data. The real arm knows its
//! links' poses from forward kinematics of the measured joints ([`crate::robot::arm`]) and takes their
//! shapes from the arm's MJCF; it knows nothing of the task's objects (nothing measures them).
//!
//! Frames: the world frame is the arm's base frame (`base_link` sits at the world origin in
//! every scene), so "in world" and "in base" name the same poses.

use std::sync::Arc;

use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::robot::arm::{self, ARM_DOF};

/// The name MuJoCo gives the world body, and the root of the recorded frame tree.
pub const WORLD_FRAME: &str = "world";

/// A primitive shape, centred on its geom frame (MuJoCo's conventions: cylinders and capsules
/// along the frame's z axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Box {
        half_extents_m: [f64; 3],
    },
    Sphere {
        radius_m: f64,
    },
    Ellipsoid {
        radii_m: [f64; 3],
    },
    Cylinder {
        radius_m: f64,
        half_length_m: f64,
    },
    /// A cylinder with hemispherical caps; `half_length_m` is the cylinder part's.
    Capsule {
        radius_m: f64,
        half_length_m: f64,
    },
    /// A plane drawn as a thin square of these half extents (an infinite MuJoCo plane, whose
    /// size is 0, gets a 1 m half extent).
    Plane {
        half_extents_m: [f64; 2],
    },
}

/// One shape on one body.
#[derive(Debug, Clone, PartialEq)]
pub struct Geom {
    /// Index into [`BodyShapes::names`].
    pub body: usize,
    pub name: String,
    pub shape: Shape,
    pub pose_in_body: Isometry3<f64>,
    pub rgba: [f32; 4],
}

/// A camera fixed to a body: where its optical frame sits and how wide it sees.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraMount {
    /// The camera's name (the model's, as [`crate::camera::CameraName`] spells it).
    pub name: String,
    /// Index into [`BodyShapes::names`].
    pub body: usize,
    /// The optical frame in the body's: +z along the view, +x right and +y down in the image
    /// (MuJoCo's camera frame looks along -z with +y up: a half turn about x apart).
    pub optical_in_body: Isometry3<f64>,
    /// Vertical field of view, degrees.
    pub fovy_deg: f64,
}

/// An env's bodies and their shapes: fixed for the env's life.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BodyShapes {
    /// Body names; index 0 is [`WORLD_FRAME`], whose pose is always the identity.
    pub names: Vec<String>,
    pub geoms: Vec<Geom>,
    /// The cameras, each fixed to one of the bodies.
    pub cameras: Vec<CameraMount>,
    /// The scene description the shapes came from (the composed MJCF of a simulated task),
    /// attached to recordings so the scene can be rebuilt.
    pub mjcf: Option<String>,
}

/// Every body's pose in the world frame at one step, in [`BodyShapes::names`] order. Shared,
/// so a step record holds it without copying.
pub type BodyPoses = Arc<[Isometry3<f64>]>;

impl BodyShapes {
    /// Every body of a compiled model and its visible primitive geoms (groups 0-2, the ones
    /// MuJoCo's viewer shows by default, and not fully transparent; meshes, height fields and
    /// SDFs are left out: no scene of ours has one).
    pub fn from_model(model: &MjModel, mjcf: Option<String>) -> Self {
        let names = (0..model.nbody() as usize)
            .map(|b| {
                model
                    .id_to_name(MjtObjBase::mjOBJ_BODY, b)
                    .filter(|n| !n.is_empty())
                    .map_or_else(|| format!("body{b}"), str::to_string)
            })
            .collect::<Vec<_>>();
        let mut geoms = Vec::new();
        for g in 0..model.ngeom() as usize {
            let size = model.geom_size()[g];
            let shape = match model.geom_type()[g] {
                MjtGeomBase::mjGEOM_BOX => Shape::Box { half_extents_m: size },
                MjtGeomBase::mjGEOM_SPHERE => Shape::Sphere { radius_m: size[0] },
                MjtGeomBase::mjGEOM_ELLIPSOID => Shape::Ellipsoid { radii_m: size },
                MjtGeomBase::mjGEOM_CYLINDER => {
                    Shape::Cylinder { radius_m: size[0], half_length_m: size[1] }
                }
                MjtGeomBase::mjGEOM_CAPSULE => {
                    Shape::Capsule { radius_m: size[0], half_length_m: size[1] }
                }
                MjtGeomBase::mjGEOM_PLANE => {
                    let half = |s: f64| if s > 0.0 { s } else { 1.0 };
                    Shape::Plane { half_extents_m: [half(size[0]), half(size[1])] }
                }
                _ => continue,
            };
            let matid = model.geom_matid()[g];
            let rgba =
                if matid >= 0 { model.mat_rgba()[matid as usize] } else { model.geom_rgba()[g] };
            if model.geom_group()[g] > 2 || rgba[3] <= 0.0 {
                continue;
            }
            geoms.push(Geom {
                body: model.geom_bodyid()[g] as usize,
                name: model
                    .id_to_name(MjtObjBase::mjOBJ_GEOM, g)
                    .filter(|n| !n.is_empty())
                    .map_or_else(|| format!("geom{g}"), str::to_string),
                shape,
                pose_in_body: pose(model.geom_pos()[g], model.geom_quat()[g]),
                rgba,
            });
        }
        // MuJoCo's camera frame to the optical one: a half turn about its x axis.
        let optical = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let cameras = (0..model.ncam() as usize)
            .filter_map(|c| {
                let name =
                    model.id_to_name(MjtObjBase::mjOBJ_CAMERA, c).filter(|n| !n.is_empty())?;
                let mount = pose(model.cam_pos()[c], model.cam_quat()[c]);
                Some(CameraMount {
                    name: name.to_string(),
                    body: model.cam_bodyid()[c] as usize,
                    optical_in_body: Isometry3::from_parts(
                        mount.translation,
                        mount.rotation * optical,
                    ),
                    fovy_deg: model.cam_fovy()[c],
                })
            })
            .collect();
        Self { names, geoms, cameras, mjcf }
    }

    /// The arm alone, as the real arm knows it: `world`, `base_link` and [`arm::LINK_NAMES`]
    /// with their shapes from the arm's MJCF (`arm_mjcf`, compiled here). The fingers and the
    /// task's objects are left out: forward kinematics places only the links.
    pub fn arm_links(arm_mjcf: &str) -> Result<Self, String> {
        let model = MjModel::from_xml_string(arm_mjcf).map_err(|e| e.to_string())?;
        let all = Self::from_model(&model, None);
        let mut names = vec![WORLD_FRAME.to_string(), arm::BASE_LINK.to_string()];
        names.extend(arm::LINK_NAMES.iter().map(|n| n.to_string()));
        let geoms = all
            .geoms
            .into_iter()
            .filter_map(|g| {
                let body = names.iter().position(|n| *n == all.names[g.body]).filter(|&b| b > 0)?;
                Some(Geom { body, ..g })
            })
            .collect();
        // The cameras on the kept links (the wrist camera; a side camera fixed to the world).
        let cameras = all
            .cameras
            .into_iter()
            .filter_map(|c| {
                let body = names.iter().position(|n| *n == all.names[c.body])?;
                Some(CameraMount { body, ..c })
            })
            .collect();
        Ok(Self { names, geoms, cameras, mjcf: None })
    }

    pub fn is_empty(&self) -> bool {
        self.names.len() <= 1 && self.geoms.is_empty()
    }
}

/// Every body's pose in the world frame from MuJoCo's current kinematics (`xpos`, `xquat`),
/// in body order: the poses [`BodyShapes::from_model`]'s names go with.
pub fn poses_from_data(data: &MjData<Arc<MjModel>>) -> BodyPoses {
    data.xpos().iter().zip(data.xquat()).map(|(p, q)| pose(*p, *q)).collect()
}

/// The poses [`BodyShapes::arm_links`]'s names go with, for measured joints `q_rad`.
pub fn arm_link_poses(q_rad: &[f64; ARM_DOF]) -> BodyPoses {
    let mut poses = vec![Isometry3::identity(), Isometry3::identity()];
    poses.extend(arm::link_poses_in_base(q_rad));
    poses.into()
}

/// A pose from a position and a (w, x, y, z) quaternion (MuJoCo's order, and the recordings').
pub fn pose(position: [f64; 3], wxyz: [f64; 4]) -> Isometry3<f64> {
    let rotation =
        UnitQuaternion::from_quaternion(Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]));
    Isometry3::from_parts(Translation3::from(Vector3::from(position)), rotation)
}

/// A site's pose in the base frame, from MuJoCo's current kinematics.
pub fn site_pose(data: &MjData<Arc<MjModel>>, site: usize) -> Isometry3<f64> {
    let position = Vector3::from(data.site_xpos()[site]);
    let rotation = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_row_slice(
        &data.site_xmat()[site],
    ));
    Isometry3::from_parts(
        Translation3::from(position),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}
