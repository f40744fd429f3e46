//! URDF mesh references: the file a `<mesh filename="...">` names (`find_mesh`) and its vertices
//! (`mesh_vertices`: STL and Wavefront OBJ; Collada is not read).
use nalgebra::{Point3, Vector3};
use std::path::{Path, PathBuf};

/// Where a URDF's meshes are looked for: its own folder, then `search`.
pub fn mesh_roots(urdf_path: &Path, search: &[PathBuf]) -> Vec<PathBuf> {
    urdf_path
        .parent()
        .map(Path::to_path_buf)
        .into_iter()
        .chain(search.iter().cloned())
        .collect()
}

/// The file a mesh reference names: `package://P/rest` as `P/rest` under a root (or `rest`, for roots
/// that are the package itself), a relative path under a root, an absolute path or `file://` as is.
pub fn find_mesh(reference: &str, roots: &[PathBuf]) -> Option<PathBuf> {
    if let Some(p) = reference.strip_prefix("file://") {
        return Path::new(p).is_file().then(|| PathBuf::from(p));
    }
    let rel = match reference.strip_prefix("package://") {
        Some(r) => r,
        None if Path::new(reference).is_absolute() => {
            return Path::new(reference)
                .is_file()
                .then(|| PathBuf::from(reference))
        }
        None => reference,
    };
    let without_package = rel.split_once('/').map(|(_, r)| r);
    roots
        .iter()
        .flat_map(|root| {
            std::iter::once(root.join(rel)).chain(without_package.map(|r| root.join(r)))
        })
        .find(|p| p.is_file())
        .and_then(|p| p.canonicalize().ok())
}

/// The vertices of the mesh file at `path` (in its own frame, multiplied entrywise by `scale`), by
/// its extension: `.stl` (binary or ASCII) or `.obj`. An error names the file and what is wrong.
pub fn mesh_vertices(path: &Path, scale: Vector3<f64>) -> Result<Vec<Point3<f64>>, String> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let raw: Vec<[f64; 3]> = match ext.as_str() {
        "stl" => {
            let mut file = std::fs::File::open(path).map_err(|e| format!("cannot open: {e}"))?;
            let mesh = stl_io::read_stl(&mut file).map_err(|e| format!("not a valid STL: {e}"))?;
            mesh.vertices.iter().map(|v| v.0.map(f64::from)).collect()
        }
        "obj" => {
            let (models, _materials) = tobj::load_obj(path, &tobj::LoadOptions::default())
                .map_err(|e| format!("not a valid OBJ: {e}"))?;
            models
                .iter()
                .flat_map(|m| m.mesh.positions.chunks_exact(3))
                .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
                .collect()
        }
        other => {
            return Err(format!(
            "meshes of type '.{other}' are not read (STL and OBJ are): convert it, or write the \
                 link's shapes by hand"
        ))
        }
    };
    if raw.is_empty() {
        return Err("the mesh has no vertices".to_string());
    }
    let scaled: Vec<Point3<f64>> = raw
        .into_iter()
        .map(|[x, y, z]| Point3::new(x * scale.x, y * scale.y, z * scale.z))
        .collect();
    if scaled.iter().any(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(format!(
            "a vertex is not a finite number (scale {} {} {})",
            scale.x, scale.y, scale.z
        ));
    }
    Ok(scaled)
}
