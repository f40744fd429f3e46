//! The robot's URDF as a recording publishes it on `/robot_description` (what Foxglove's 3-D panel draws
//! the robot from). Primitive geometry (boxes, cylinders, spheres) is in the text itself. Mesh files
//! are referenced, not embedded: each `package://P/rest` or relative mesh path that exists under one of
//! the search folders (the URDF's own first) becomes an absolute `file://` URL, which Foxglove's
//! desktop app and Rerun load from this machine; a mesh found nowhere keeps its reference and is
//! listed in `unresolved`, so the recorder can say that the viewer will not find it.
use std::path::{Path, PathBuf};
use wbmpc_core::model::{find_mesh, mesh_roots};

/// The URDF text to publish and what became of its meshes.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotDescription {
    pub urdf: String,
    /// mesh references rewritten to `file://` URLs
    pub resolved: usize,
    /// mesh references found under no search folder (kept as they were)
    pub unresolved: Vec<String>,
}

/// Read `urdf_path` and resolve its mesh references against `search` (after the URDF's folder).
pub fn robot_description(
    urdf_path: &Path,
    search: &[PathBuf],
) -> std::io::Result<RobotDescription> {
    let text = std::fs::read_to_string(urdf_path)?;
    Ok(resolve_meshes(&text, &mesh_roots(urdf_path, search)))
}

/// `text` with the `filename="..."` of every `<mesh>` element resolved against `roots`.
pub fn resolve_meshes(text: &str, roots: &[PathBuf]) -> RobotDescription {
    const MESH: &str = "<mesh";
    const ATTR: &str = "filename=\"";
    let mut out = String::with_capacity(text.len() + 1024);
    let mut resolved = 0;
    let mut unresolved = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find(MESH) {
        let (before, from_mesh) = rest.split_at(at);
        out.push_str(before);
        let end = from_mesh.find('>').map_or(from_mesh.len(), |e| e + 1);
        let element = &from_mesh[..end];
        match element.find(ATTR) {
            Some(a) => {
                let start = a + ATTR.len();
                let len = element[start..].find('"').unwrap_or(0);
                let reference = &element[start..start + len];
                out.push_str(&element[..start]);
                match find_mesh(reference, roots) {
                    Some(path) => {
                        resolved += 1;
                        out.push_str(&format!("file://{}", path.display()));
                    }
                    None => {
                        if !unresolved.iter().any(|u| u == reference) {
                            unresolved.push(reference.to_string());
                        }
                        out.push_str(reference);
                    }
                }
                out.push_str(&element[start + len..]);
            }
            None => out.push_str(element),
        }
        rest = &from_mesh[end..];
    }
    out.push_str(rest);
    RobotDescription {
        urdf: out,
        resolved,
        unresolved,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitive_urdfs_are_published_as_they_are() {
        let urdf =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots/panda_diffdrive.urdf");
        let d = robot_description(&urdf, &[]).unwrap();
        assert_eq!(d.urdf, std::fs::read_to_string(&urdf).unwrap());
        assert_eq!((d.resolved, d.unresolved.len()), (0, 0));
    }

    #[test]
    fn meshes_found_become_file_urls_and_the_others_are_listed() {
        let dir = std::env::temp_dir().join(format!("wbmpc-meshes-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("arm/meshes")).unwrap();
        std::fs::write(dir.join("arm/meshes/link1.stl"), b"solid").unwrap();
        let text = r#"<robot><link name="a"><visual><geometry><mesh filename="package://arm/meshes/link1.stl" scale="1 1 1"/></geometry></visual>
<collision><geometry><mesh filename="package://arm/meshes/missing.obj"/></geometry></collision></link></robot>"#;
        let d = resolve_meshes(text, std::slice::from_ref(&dir));
        let abs = dir.join("arm/meshes/link1.stl").canonicalize().unwrap();
        assert!(
            d.urdf.contains(&format!(
                "filename=\"file://{}\" scale=\"1 1 1\"/>",
                abs.display()
            )),
            "{}",
            d.urdf
        );
        assert!(d
            .urdf
            .contains("filename=\"package://arm/meshes/missing.obj\""));
        assert_eq!(d.resolved, 1);
        assert_eq!(
            d.unresolved,
            vec!["package://arm/meshes/missing.obj".to_string()]
        );
        let _ = std::fs::remove_dir_all(dir);
    }
}
