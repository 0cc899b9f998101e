//! The contact model: from a wrench on the grasped object to what each gel
//! feels, and from that load to the gel's displacement field.
//!
//! Frames (docs/src/model-contract.md): in the tool frame T, z is the approach axis, y
//! points from the right finger to the left one, x = y × z. Each sensor has
//! its own frame S: u along image columns, v along image rows, n = u × v the
//! gel normal, pointing out of the gel towards the object. A [`Mounting`] is
//! the rotation from T to S.

use nalgebra::{Rotation3, Vector3};

/// A wrench on the grasped object at the grasp centre, in the tool frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wrench {
    /// Force, newtons.
    pub force: Vector3<f64>,
    /// Torque, newton-metres.
    pub torque: Vector3<f64>,
}

impl Wrench {
    /// A pure force.
    pub fn force(fx: f64, fy: f64, fz: f64) -> Self {
        Wrench {
            force: Vector3::new(fx, fy, fz),
            torque: Vector3::zeros(),
        }
    }
}

/// How the object is held: the grip force and the distance between the gels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grasp {
    /// Normal force each finger presses with when nothing else acts, N.
    pub grip_force_n: f64,
    /// Distance between the two gel surfaces (the object's width), m.
    pub finger_separation_m: f64,
}

impl Default for Grasp {
    fn default() -> Self {
        Grasp {
            grip_force_n: 15.0,
            finger_separation_m: 0.04,
        }
    }
}

/// What one finger's gel feels, in the tool frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FingerLoad {
    /// Force the object drags the gel with, N (its y component is normal).
    pub force: Vector3<f64>,
    /// Torque about the closing axis the object twists the gel with, N·m.
    pub torque_y: f64,
}

impl Grasp {
    /// Splits a wrench on the object between the fingers, left then right.
    ///
    /// Tangential force and torsion about the closing axis are shared
    /// equally; force along the closing axis loads one finger and unloads the
    /// other; torque about x and z becomes opposite tangential forces on the
    /// two fingers (a couple across the separation). Normal loads include the
    /// grip and never go below zero (the gel cannot pull).
    pub fn finger_loads(&self, wrench: &Wrench) -> [FingerLoad; 2] {
        let f = wrench.force;
        let t = wrench.torque;
        let d = self.finger_separation_m.max(1e-6);
        // Left finger at +y·d/2, right at −y·d/2; r × f summed over both
        // fingers reproduces the torque about x and z.
        let couple_z = t.x / d;
        let couple_x = -t.z / d;
        let left_normal = (self.grip_force_n + f.y / 2.0).max(0.0);
        let right_normal = (self.grip_force_n - f.y / 2.0).max(0.0);
        [
            FingerLoad {
                force: Vector3::new(f.x / 2.0 + couple_x, left_normal, f.z / 2.0 + couple_z),
                torque_y: t.y / 2.0,
            },
            FingerLoad {
                force: Vector3::new(f.x / 2.0 - couple_x, -right_normal, f.z / 2.0 - couple_z),
                torque_y: t.y / 2.0,
            },
        ]
    }
}

/// The rotation from the tool frame to a sensor's frame (calibration data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mounting {
    /// Maps tool-frame vectors to `(u, v, n)` sensor coordinates.
    pub tool_to_sensor: Rotation3<f64>,
}

impl Mounting {
    /// The left finger's sensor as mounted on the reference gripper: u along
    /// +x, v along +z, so the gel normal is −y (towards the right finger).
    pub fn left() -> Self {
        Mounting {
            tool_to_sensor: Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
                1.0, 0.0, 0.0, //
                0.0, 0.0, 1.0, //
                0.0, -1.0, 0.0,
            )),
        }
    }

    /// The right finger's sensor, facing the left one: u along −x, v along
    /// +z, gel normal +y.
    pub fn right() -> Self {
        Mounting {
            tool_to_sensor: Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
                -1.0, 0.0, 0.0, //
                0.0, 0.0, 1.0, //
                0.0, 1.0, 0.0,
            )),
        }
    }

    /// This mounting with the sensor turned in its own plane by `angle`
    /// radians about its normal (a sensor fitted at another angle).
    pub fn rotated_in_plane(self, angle: f64) -> Self {
        let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), -angle);
        Mounting {
            tool_to_sensor: turn * self.tool_to_sensor,
        }
    }

    /// The mounting of a sensor on the given side, as on the reference gripper.
    pub fn for_side(side: tactile::frame::SensorId) -> Self {
        match side {
            tactile::frame::SensorId::Left => Mounting::left(),
            tactile::frame::SensorId::Right => Mounting::right(),
        }
    }

    /// Expresses a finger's load in this sensor's frame.
    pub fn to_sensor(&self, load: &FingerLoad) -> ContactLoad {
        let f = self.tool_to_sensor * load.force;
        // Pressing into the gel is force against its normal.
        let torsion = (self.tool_to_sensor * Vector3::new(0.0, load.torque_y, 0.0)).z;
        ContactLoad {
            shear: [f.x, f.y],
            normal: (-f.z).max(0.0),
            torsion,
        }
    }
}

/// A load on one gel in its own frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactLoad {
    /// Tangential force along u and v, N.
    pub shear: [f64; 2],
    /// Normal (pressing) force, N.
    pub normal: f64,
    /// Torque about the gel normal, N·m.
    pub torsion: f64,
}

/// Where the object touches the gel and how far the deformation spreads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPatch {
    /// Centre, `[u, v]` pixels (column, row).
    pub centre: [f64; 2],
    /// Radius at which the deformation has fallen to a quarter, pixels.
    pub radius_px: f64,
}

/// The gel's compliance: displacement per unit load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactGain {
    /// Shear displacement at the patch centre per newton of tangential force, px/N.
    pub shear_px_per_n: f64,
    /// Twist angle at the patch centre per newton-metre of torsion, rad/(N·m).
    pub torsion_rad_per_nm: f64,
    /// Radial displacement at one patch radius per newton of normal force, px/N.
    pub dilation_px_per_n: f64,
    /// Relative brightening of the patch per newton of normal force.
    pub brightness_per_n: f64,
}

impl Default for ContactGain {
    fn default() -> Self {
        // A GelSlim 4.0 gel shows a few pixels of shear for a few newtons
        // and visibly brightens where pressed; these put typical human pushes
        // (1–10 N) in the 0.5–5 px range the reference pairs cover.
        ContactGain {
            shear_px_per_n: 0.5,
            torsion_rad_per_nm: 0.6,
            dilation_px_per_n: 0.06,
            brightness_per_n: 0.004,
        }
    }
}

impl ContactPatch {
    /// Weight of the deformation at `p`: 1 at the centre, ¼ at one radius,
    /// decaying as r⁻⁴ beyond (no exponential in the inner loop).
    pub fn weight(&self, p: [f64; 2]) -> f64 {
        let du = p[0] - self.centre[0];
        let dv = p[1] - self.centre[1];
        let s = 1.0 + (du * du + dv * dv) / (self.radius_px * self.radius_px);
        1.0 / (s * s)
    }

    /// Displacement of the gel material at undeformed position `q` under
    /// `load`: shear, twist about the patch centre, and radial dilation,
    /// `[du, dv]` pixels.
    pub fn displacement(&self, gain: &ContactGain, load: &ContactLoad, q: [f64; 2]) -> [f64; 2] {
        let w = self.weight(q);
        let ru = q[0] - self.centre[0];
        let rv = q[1] - self.centre[1];
        let theta = gain.torsion_rad_per_nm * load.torsion;
        let dil = gain.dilation_px_per_n * load.normal / self.radius_px;
        [
            w * (gain.shear_px_per_n * load.shear[0] - theta * rv + dil * ru),
            w * (gain.shear_px_per_n * load.shear[1] + theta * ru + dil * rv),
        ]
    }

    /// The undeformed position whose material sits at `p` under `load`
    /// (fixed-point inversion of `q + d(q) = p`; converges for the smooth,
    /// small displacements of a gel).
    pub fn source_of(&self, gain: &ContactGain, load: &ContactLoad, p: [f64; 2]) -> [f64; 2] {
        let mut q = p;
        for _ in 0..4 {
            let d = self.displacement(gain, load, q);
            q = [p[0] - d[0], p[1] - d[1]];
        }
        q
    }
}
