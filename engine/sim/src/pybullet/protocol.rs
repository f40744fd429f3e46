//! The wire protocol of sim/wbmpc_sim (server.py, protocol.py): frames of a 4-byte little-endian length and a JSON
//! payload; one `Request` (tagged by "op") per `Reply` (tagged by "type"), after the server's `Hello`.
use std::collections::BTreeMap;
use std::io::Read;
use std::sync::mpsc;

use serde::{Deserialize, Serialize};

use crate::backend::{Contact, GripperCommand, GripperState};

/// Protocol version this client speaks (sim/wbmpc_sim/protocol.py).
pub const PROTOCOL_VERSION: u32 = 1;
const MAX_FRAME: usize = 64 * 1024 * 1024;

#[derive(Deserialize, Debug, Clone)]
pub struct JointRow {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub effort: f64,
}

#[derive(Deserialize, Debug, Clone)]
pub struct HelloJoints {
    pub arm: Vec<JointRow>,
    pub wheels: Vec<JointRow>,
    pub gripper: Vec<JointRow>,
}

#[derive(Deserialize, Debug, Clone)]
pub struct HelloBase {
    pub kind: String,
    pub wheel_radius_m: f64,
    pub track_width_m: f64,
    /// diff-drive only (null for an omni base)
    #[serde(default)]
    pub wheel_speed_max_radps: Option<f64>,
}

#[derive(Deserialize, Debug, Clone)]
pub struct HelloWorldJoint {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
}

#[derive(Deserialize, Debug, Clone)]
pub struct HelloWorld {
    pub name: String,
    pub path: String,
    pub joints: Vec<HelloWorldJoint>,
    pub objects: Vec<String>,
}

/// The simulator's handshake.
#[derive(Deserialize, Debug, Clone)]
pub struct Hello {
    pub protocol: u32,
    pub pybullet_version: String,
    pub robot: String,
    pub urdf: String,
    pub base_link: String,
    pub ee_link: String,
    pub base: HelloBase,
    pub joints: HelloJoints,
    pub links: Vec<String>,
    pub nx: usize,
    pub nu: usize,
    pub dt_physics_s: f64,
    pub substeps_per_command: usize,
    pub world: HelloWorld,
}

#[derive(Deserialize, Debug)]
pub(super) struct StateMsg {
    pub(super) t: f64,
    pub(super) x: Vec<f64>,
    pub(super) world_joints: BTreeMap<String, f64>,
    pub(super) grasped: bool,
    /// the fingers: at rest open / closed, or moving (older servers do not send it: open)
    #[serde(default)]
    pub(super) gripper: GripperState,
    pub(super) contacts: Vec<Contact>,
}

#[derive(Deserialize, Debug)]
pub(super) struct PoseMsg {
    pub(super) position: [f64; 3],
    pub(super) quaternion_xyzw: [f64; 4],
}

#[derive(Deserialize, Debug)]
#[serde(tag = "type", rename_all = "snake_case")]
pub(super) enum Reply {
    Hello(Box<Hello>),
    State(StateMsg),
    Error {
        #[serde(default)]
        kind: String,
        message: String,
    },
    Ok {},
    Pong {},
    Bye {},
    Frames {
        frames: BTreeMap<String, PoseMsg>,
    },
    Aabbs {
        aabbs: Vec<Aabb>,
    },
    Camera {
        width: u32,
        height: u32,
        data_base64: String,
        render_ms: f64,
    },
}

/// Every request the server takes, as it goes on the wire: `{"op": "step", "u": [...], ...}`.
#[derive(Serialize, Debug)]
#[serde(tag = "op", rename_all = "snake_case")]
pub(super) enum Request<'a> {
    Reset {
        x: &'a [f64],
        world_joints: BTreeMap<&'a str, f64>,
    },
    Step {
        u: &'a [f64],
        x_ref: &'a [f64],
        gripper: GripperCommand,
        dt: f64,
    },
    Force {
        link: &'a str,
        force_n: [f64; 3],
        duration_s: f64,
    },
    Camera {
        width: u32,
        height: u32,
    },
    Frames,
    Aabbs,
    Ping,
    Close,
}

/// An obstacle's axis-aligned bounding box in pybullet (padded by Bullet's collision margin, a few cm).
#[derive(Deserialize, Debug, Clone)]
pub struct Aabb {
    /// object name, or "door/wall", "door/leaf", "door/handle"
    pub name: String,
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

/// One RGB frame from the TinyRenderer.
#[derive(Clone, Debug)]
pub struct CameraFrame {
    pub width: u32,
    pub height: u32,
    /// row-major RGB, 3 bytes per pixel
    pub rgb: Vec<u8>,
    pub render_ms: f64,
}

/// The reader thread: frames from the child's stdout until it closes (then one `Err` with the reason).
pub(super) fn read_frames(mut stdout: impl Read, tx: mpsc::Sender<Result<Vec<u8>, String>>) {
    loop {
        let mut head = [0u8; 4];
        if let Err(e) = stdout.read_exact(&mut head) {
            let _ = tx.send(Err(format!("simulator output closed: {e}")));
            return;
        }
        let n = u32::from_le_bytes(head) as usize;
        if n > MAX_FRAME {
            let _ = tx.send(Err(format!("frame of {n} bytes exceeds {MAX_FRAME}")));
            return;
        }
        let mut body = vec![0u8; n];
        if let Err(e) = stdout.read_exact(&mut body) {
            let _ = tx.send(Err(format!("simulator output closed mid-frame: {e}")));
            return;
        }
        if tx.send(Ok(body)).is_err() {
            return; // the backend is gone
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_parse() {
        let r: Reply =
            serde_json::from_str(r#"{"type":"error","kind":"command","message":"no"}"#).unwrap();
        assert!(matches!(r, Reply::Error { .. }));
        let r: Reply = serde_json::from_str(
            r#"{"type":"state","t":0.01,"x":[0,0,0],"world_joints":{"door/hinge":0.1},"grasped":true,
               "contacts":[{"robot_link":"panda_hand","other":"door/leaf","normal_force_n":3.0}],"qd":[]}"#,
        )
        .unwrap();
        let Reply::State(s) = r else { panic!() };
        assert!(s.grasped && s.contacts[0].other == "door/leaf");
        assert_eq!(s.gripper, GripperState::Open, "absent: open");
        assert!(serde_json::from_str::<Reply>(r#"{"type":"surprise"}"#).is_err());
    }

    #[test]
    fn requests_go_on_the_wire_tagged_by_op() {
        let json = |r: &Request| serde_json::to_string(r).unwrap();
        assert_eq!(json(&Request::Ping), r#"{"op":"ping"}"#);
        assert_eq!(
            json(&Request::Step {
                u: &[0.5],
                x_ref: &[1.0, 2.0],
                gripper: GripperCommand::Close,
                dt: 0.01
            }),
            r#"{"op":"step","u":[0.5],"x_ref":[1.0,2.0],"gripper":"close","dt":0.01}"#
        );
        assert_eq!(
            json(&Request::Reset {
                x: &[0.0],
                world_joints: [("door/hinge", 0.5)].into_iter().collect()
            }),
            r#"{"op":"reset","x":[0.0],"world_joints":{"door/hinge":0.5}}"#
        );
        assert_eq!(
            json(&Request::Force {
                link: "base_link",
                force_n: [1.0, 0.0, 0.0],
                duration_s: 0.5
            }),
            r#"{"op":"force","link":"base_link","force_n":[1.0,0.0,0.0],"duration_s":0.5}"#
        );
        assert_eq!(
            json(&Request::Camera {
                width: 32,
                height: 24
            }),
            r#"{"op":"camera","width":32,"height":24}"#
        );
    }

    #[test]
    fn an_omni_hello_has_no_wheel_speed() {
        let base: HelloBase = serde_json::from_str(
            r#"{"kind":"omni","wheel_radius_m":0.0,"track_width_m":0.0,"wheel_speed_max_radps":null}"#,
        )
        .unwrap();
        assert_eq!(base.wheel_speed_max_radps, None);
    }
}
