//! Numbers, vectors, rotations and poses: the geometry scripts compute keypoints with (SI units,
//! radians; ints are accepted wherever a number is).
use rhai::plugin::*;

/// Numbers and vectors.
#[export_module]
pub(crate) mod vectors {
    use crate::api::coerce::{finite, rt, Res, Vec2, Vec3};
    use rhai::Dynamic;

    /// Degrees to radians.
    /// ```rhai
    /// let a = deg(90);
    /// ```
    #[rhai_fn(return_raw)]
    pub fn deg(x: Dynamic) -> Res<f64> {
        Ok(finite(&x, "deg(x)")?.to_radians())
    }

    /// A 3-D vector in metres (ints are fine); `.x .y .z`, `+ - *`, `norm() dot() cross() normalized()`.
    /// ```rhai
    /// let p = vec3(1.3, 0.2, 0.7);
    /// ```
    #[rhai_fn(return_raw)]
    pub fn vec3(x: Dynamic, y: Dynamic, z: Dynamic) -> Res<Vec3> {
        Ok(Vec3::new(
            finite(&x, "vec3 x")?,
            finite(&y, "vec3 y")?,
            finite(&z, "vec3 z")?,
        ))
    }

    /// A 2-D vector (base positions on the floor); `.x .y`, `+ - *`, `norm()`.
    /// ```rhai
    /// let b = vec2(-0.5, 0);
    /// ```
    #[rhai_fn(return_raw)]
    pub fn vec2(x: Dynamic, y: Dynamic) -> Res<Vec2> {
        Ok(Vec2::new(finite(&x, "vec2 x")?, finite(&y, "vec2 y")?))
    }

    /// The x component.
    /// ```rhai
    /// let x = vec3(1, 2, 3).x;
    /// ```
    #[rhai_fn(get = "x", pure)]
    pub fn x3(v: &mut Vec3) -> f64 {
        v.x
    }
    /// The y component.
    /// ```rhai
    /// let y = vec3(1, 2, 3).y;
    /// ```
    #[rhai_fn(get = "y", pure)]
    pub fn y3(v: &mut Vec3) -> f64 {
        v.y
    }
    /// The z component.
    /// ```rhai
    /// let z = vec3(1, 2, 3).z;
    /// ```
    #[rhai_fn(get = "z", pure)]
    pub fn z3(v: &mut Vec3) -> f64 {
        v.z
    }
    #[rhai_fn(get = "x", pure)]
    pub fn x2(v: &mut Vec2) -> f64 {
        v.x
    }
    #[rhai_fn(get = "y", pure)]
    pub fn y2(v: &mut Vec2) -> f64 {
        v.y
    }

    /// The sum of two vectors.
    /// ```rhai
    /// let p = vec3(1, 0, 0) + vec3(0, 0, 0.5);
    /// ```
    #[rhai_fn(name = "+")]
    pub fn add3(a: Vec3, b: Vec3) -> Vec3 {
        a + b
    }
    #[rhai_fn(name = "+")]
    pub fn add2(a: Vec2, b: Vec2) -> Vec2 {
        a + b
    }
    /// The difference of two vectors, or the negated vector.
    /// ```rhai
    /// let d = vec2(2, 0) - vec2(0.5, 0);
    /// ```
    #[rhai_fn(name = "-")]
    pub fn sub3(a: Vec3, b: Vec3) -> Vec3 {
        a - b
    }
    #[rhai_fn(name = "-")]
    pub fn neg3(a: Vec3) -> Vec3 {
        -a
    }
    #[rhai_fn(name = "-")]
    pub fn sub2(a: Vec2, b: Vec2) -> Vec2 {
        a - b
    }
    #[rhai_fn(name = "-")]
    pub fn neg2(a: Vec2) -> Vec2 {
        -a
    }
    /// A vector scaled by a number (on either side).
    /// ```rhai
    /// let v = vec3(0, 0, 1) * 0.1;
    /// ```
    #[rhai_fn(name = "*")]
    pub fn scale3(a: Vec3, s: f64) -> Vec3 {
        a * s
    }
    #[rhai_fn(name = "*")]
    pub fn scale3_int(a: Vec3, s: i64) -> Vec3 {
        a * s as f64
    }
    #[rhai_fn(name = "*")]
    pub fn scaled3(s: f64, a: Vec3) -> Vec3 {
        a * s
    }
    #[rhai_fn(name = "*")]
    pub fn scaled3_int(s: i64, a: Vec3) -> Vec3 {
        a * s as f64
    }
    #[rhai_fn(name = "*")]
    pub fn scale2(a: Vec2, s: f64) -> Vec2 {
        a * s
    }
    #[rhai_fn(name = "*")]
    pub fn scaled2(s: f64, a: Vec2) -> Vec2 {
        a * s
    }
    #[rhai_fn(name = "*")]
    pub fn scale2_int(a: Vec2, s: i64) -> Vec2 {
        a * s as f64
    }
    #[rhai_fn(name = "*")]
    pub fn scaled2_int(s: i64, a: Vec2) -> Vec2 {
        a * s as f64
    }

    /// The vector's length.
    /// ```rhai
    /// let d = (vec3(1, 2, 2) - vec3(0, 0, 0)).norm();
    /// ```
    #[rhai_fn(name = "norm", pure)]
    pub fn norm3(v: &mut Vec3) -> f64 {
        v.norm()
    }
    #[rhai_fn(name = "norm", pure)]
    pub fn norm2(v: &mut Vec2) -> f64 {
        v.norm()
    }
    /// The dot product.
    /// ```rhai
    /// let c = vec3(1, 0, 0).dot(vec3(0.5, 0.5, 0));
    /// ```
    pub fn dot(a: Vec3, b: Vec3) -> f64 {
        a.dot(&b)
    }
    /// The cross product.
    /// ```rhai
    /// let z = vec3(1, 0, 0).cross(vec3(0, 1, 0));
    /// ```
    pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
        a.cross(&b)
    }
    /// The unit vector along `v` (an error for a zero vector).
    /// ```rhai
    /// let n = vec3(3, 4, 0).normalized();
    /// ```
    #[rhai_fn(return_raw)]
    pub fn normalized(v: Vec3) -> Res<Vec3> {
        v.try_normalize(1e-12)
            .ok_or_else(|| rt("cannot normalise a zero vector"))
    }

    /// The vector as script code (what `print` shows).
    /// ```rhai
    /// print(vec3(1, 2, 3));
    /// ```
    #[rhai_fn(name = "to_string", name = "to_debug", pure)]
    pub fn show3(v: &mut Vec3) -> String {
        format!("vec3({}, {}, {})", v.x, v.y, v.z)
    }
    #[rhai_fn(name = "to_string", name = "to_debug", pure)]
    pub fn show2(v: &mut Vec2) -> String {
        format!("vec2({}, {})", v.x, v.y)
    }
}

/// Rotations.
#[export_module]
pub(crate) mod rotations {
    use crate::api::coerce::{finite, rt, vec3_of, Res, Rot, Vec3};
    use nalgebra::Unit;
    use rhai::Dynamic;

    /// A rotation from roll, pitch and yaw (rad, about the fixed X, Y, Z axes).
    /// ```rhai
    /// let r = rot_rpy(deg(180), 0, 0);
    /// ```
    #[rhai_fn(return_raw)]
    pub fn rot_rpy(roll: Dynamic, pitch: Dynamic, yaw: Dynamic) -> Res<Rot> {
        Ok(Rot::from_euler_angles(
            finite(&roll, "roll")?,
            finite(&pitch, "pitch")?,
            finite(&yaw, "yaw")?,
        ))
    }
    /// A rotation of `angle` rad about `axis`.
    /// ```rhai
    /// let r = rot_axis_angle(vec3(0, 0, 1), deg(30));
    /// ```
    #[rhai_fn(return_raw)]
    pub fn rot_axis_angle(axis: Dynamic, angle: Dynamic) -> Res<Rot> {
        let axis = Unit::try_new(vec3_of(&axis, "axis")?, 1e-12)
            .ok_or_else(|| rt("axis must not be zero"))?;
        Ok(Rot::from_axis_angle(&axis, finite(&angle, "angle")?))
    }
    /// No rotation.
    /// ```rhai
    /// let r = rot_identity();
    /// ```
    pub fn rot_identity() -> Rot {
        Rot::identity()
    }
    /// Rotations compose, and turn vectors.
    /// ```rhai
    /// let v = rot_rpy(0, 0, deg(90)) * rot_rpy(0, 0, deg(90)) * vec3(1, 0, 0);
    /// ```
    #[rhai_fn(name = "*")]
    pub fn compose(a: Rot, b: Rot) -> Rot {
        a * b
    }
    #[rhai_fn(name = "*")]
    pub fn turn(a: Rot, v: Vec3) -> Vec3 {
        a * v
    }
    /// The inverse rotation.
    /// ```rhai
    /// let a = (rot_rpy(0, 0, 0.3).inverse() * rot_rpy(0, 0, 0.5)).angle();
    /// ```
    #[rhai_fn(name = "inverse")]
    pub fn inverse(r: Rot) -> Rot {
        r.inverse()
    }
    /// The rotation's angle, rad.
    /// ```rhai
    /// let a = rot_rpy(0, 0, 0.3).angle();
    /// ```
    #[rhai_fn(pure)]
    pub fn angle(r: &mut Rot) -> f64 {
        r.angle()
    }
    /// The yaw of the rotation (roll-pitch-yaw), rad.
    /// ```rhai
    /// let y = rot_rpy(0, 0, 0.3).yaw;
    /// ```
    #[rhai_fn(get = "yaw", pure)]
    pub fn yaw(r: &mut Rot) -> f64 {
        r.euler_angles().2
    }
    /// The rotation as script code (what `print` shows).
    /// ```rhai
    /// print(rot_rpy(0, 0, 0.3));
    /// ```
    #[rhai_fn(name = "to_string", name = "to_debug", pure)]
    pub fn show(r: &mut Rot) -> String {
        let (roll, pitch, yaw) = r.euler_angles();
        format!("rot_rpy({roll}, {pitch}, {yaw})")
    }
}

/// Poses.
#[export_module]
pub(crate) mod poses {
    use crate::api::coerce::{finite, vec3_of, Pose, Res, Rot, Vec3};
    use nalgebra::Translation3;
    use rhai::Dynamic;

    /// A pose in the world: a position and a rotation (none if left out); `.position .rotation
    /// .x_axis .y_axis .z_axis`, `Pose * Pose`, `Pose * Vec3`, `inverse()`.
    /// ```rhai
    /// let p = pose(vec3(1, 0, 0.8), rot_rpy(deg(180), 0, 0));
    /// ```
    #[rhai_fn(name = "pose", return_raw)]
    pub fn at(position: Dynamic) -> Res<Pose> {
        let p = vec3_of(&position, "pose position")?;
        Ok(Pose::translation(p.x, p.y, p.z))
    }
    #[rhai_fn(name = "pose", return_raw)]
    pub fn pose(position: Dynamic, rotation: Rot) -> Res<Pose> {
        let p = vec3_of(&position, "pose position")?;
        Ok(Pose::from_parts(Translation3::from(p), rotation))
    }
    /// The pose's position.
    /// ```rhai
    /// let p = frame("door/handle").position;
    /// ```
    #[rhai_fn(get = "position", pure)]
    pub fn position(p: &mut Pose) -> Vec3 {
        p.translation.vector
    }
    /// The pose's rotation.
    /// ```rhai
    /// let r = frame("door/handle").rotation;
    /// ```
    #[rhai_fn(get = "rotation", pure)]
    pub fn rotation(p: &mut Pose) -> Rot {
        p.rotation
    }
    /// The pose's x axis in the world.
    /// ```rhai
    /// let a = frame("door/hinge").x_axis;
    /// ```
    #[rhai_fn(get = "x_axis", pure)]
    pub fn x_axis(p: &mut Pose) -> Vec3 {
        p.rotation * Vec3::x()
    }
    /// The pose's y axis in the world.
    /// ```rhai
    /// let a = frame("door/hinge").y_axis;
    /// ```
    #[rhai_fn(get = "y_axis", pure)]
    pub fn y_axis(p: &mut Pose) -> Vec3 {
        p.rotation * Vec3::y()
    }
    /// The pose's z axis in the world (the gripper's approach axis for an EE pose).
    /// ```rhai
    /// let a = frame("door/hinge").z_axis;
    /// ```
    #[rhai_fn(get = "z_axis", pure)]
    pub fn z_axis(p: &mut Pose) -> Vec3 {
        p.rotation * Vec3::z()
    }
    /// Poses compose, and map points from the pose's frame into the world.
    /// ```rhai
    /// let p = frame("door/hinge") * vec3(0.8, 0, 0);
    /// ```
    #[rhai_fn(name = "*")]
    pub fn compose(a: Pose, b: Pose) -> Pose {
        a * b
    }
    #[rhai_fn(name = "*")]
    pub fn map(a: Pose, v: Vec3) -> Vec3 {
        a.transform_point(&v.into()).coords
    }
    /// The inverse pose.
    /// ```rhai
    /// let hinge_from_world = frame("door/hinge").inverse();
    /// ```
    #[rhai_fn(name = "inverse")]
    pub fn inverse(p: Pose) -> Pose {
        p.inverse()
    }
    /// The pose shifted by a world-frame displacement.
    /// ```rhai
    /// let up = target.moved(vec3(0, 0, 0.1));
    /// ```
    #[rhai_fn(return_raw)]
    pub fn moved(pose: Pose, displacement: Dynamic) -> Res<Pose> {
        let d = vec3_of(&displacement, "moved(displacement)")?;
        Ok(Pose::from_parts(
            Translation3::from(pose.translation.vector + d),
            pose.rotation,
        ))
    }
    /// The pose shifted along its own axes.
    /// ```rhai
    /// let pre = handle.offset(0, 0, -0.1);
    /// ```
    #[rhai_fn(return_raw)]
    pub fn offset(pose: Pose, x: Dynamic, y: Dynamic, z: Dynamic) -> Res<Pose> {
        let d = Vec3::new(
            finite(&x, "offset x")?,
            finite(&y, "offset y")?,
            finite(&z, "offset z")?,
        );
        Ok(pose * Pose::translation(d.x, d.y, d.z))
    }
    /// The pose turned about its own origin (the rotation is in its own frame).
    /// ```rhai
    /// let p = target.rotated(rot_rpy(0, 0, deg(90)));
    /// ```
    pub fn rotated(pose: Pose, rotation: Rot) -> Pose {
        Pose::from_parts(pose.translation, pose.rotation * rotation)
    }
    /// The pre-grasp pose `distance` m back along the target's z axis (the gripper's approach axis).
    /// ```rhai
    /// let pre = approach(frame("door/handle"), 0.1);
    /// ```
    #[rhai_fn(return_raw)]
    pub fn approach(target: Pose, distance: Dynamic) -> Res<Pose> {
        let d = finite(&distance, "approach distance")?;
        let back = target.rotation * Vec3::z() * d;
        Ok(Pose::from_parts(
            Translation3::from(target.translation.vector - back),
            target.rotation,
        ))
    }
    /// The pose as script code (what `print` shows).
    /// ```rhai
    /// print(frame("door/handle"));
    /// ```
    #[rhai_fn(name = "to_string", name = "to_debug", pure)]
    pub fn show(p: &mut Pose) -> String {
        let t = p.translation.vector;
        let (roll, pitch, yaw) = p.rotation.euler_angles();
        format!(
            "pose(vec3({}, {}, {}), rot_rpy({roll}, {pitch}, {yaw}))",
            t.x, t.y, t.z
        )
    }
}
