//! nalgebra poses, simulation time and RGBA colours as Foxglove message types (protobuf-encoded by the
//! `foxglove` crate).
use foxglove::messages::{Color, FrameTransform, Point3, Pose, Quaternion, Timestamp, Vector3};
use nalgebra::{Isometry3, UnitQuaternion};

/// Simulation time `t` (s, clamped at 0) as a Foxglove timestamp: the recordings' clock starts at 0.
pub fn timestamp(t: f64) -> Timestamp {
    Timestamp::saturating_from_epoch_secs_f64(t.max(0.0))
}

/// Simulation time as MCAP log time, ns.
pub fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

pub fn vector3(v: &nalgebra::Vector3<f64>) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

pub fn point3(p: [f64; 3]) -> Point3 {
    Point3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

pub fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    let c = q.coords; // [x, y, z, w]
    Quaternion {
        x: c[0],
        y: c[1],
        z: c[2],
        w: c[3],
    }
}

pub fn pose(iso: &Isometry3<f64>) -> Pose {
    Pose {
        position: Some(vector3(&iso.translation.vector)),
        orientation: Some(quaternion(&iso.rotation)),
    }
}

pub fn color(rgba: [f64; 4]) -> Color {
    Color {
        r: rgba[0],
        g: rgba[1],
        b: rgba[2],
        a: rgba[3],
    }
}

/// The transform `parent_from_child` at time `t`.
pub fn transform(
    t: f64,
    parent: &str,
    child: &str,
    parent_from_child: &Isometry3<f64>,
) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(t)),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(vector3(&parent_from_child.translation.vector)),
        rotation: Some(quaternion(&parent_from_child.rotation)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_splits_into_seconds_and_nanoseconds() {
        let ts = timestamp(1.25);
        assert_eq!((ts.sec(), ts.nsec()), (1, 250_000_000));
        let ts = timestamp(-1.0);
        assert_eq!((ts.sec(), ts.nsec()), (0, 0));
        assert_eq!(nanos(2.5), 2_500_000_000);
    }

    #[test]
    fn quaternions_keep_nalgebra_order_as_named_fields() {
        let q = UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 1.0);
        let f = quaternion(&q);
        assert!((f.w - 0.5f64.cos()).abs() < 1e-15 && (f.z - 0.5f64.sin()).abs() < 1e-15);
        assert_eq!((f.x, f.y), (0.0, 0.0));
    }
}
