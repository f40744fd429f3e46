//! Import resolution confined to the search path: `import "door_tools"` finds `door_tools.rhai` or
//! `door_tools/lib.rhai` under one of the roots; `..`, absolute paths and symlinks out of a root are
//! refused; a library folder's `library.toml` must ask for our API version.
use crate::error::{Origin, ScriptError, ScriptErrorKind};
use crate::session::{parse_error, Session};
use rhai::{Dynamic, Engine, EvalAltResult, Module, ModuleResolver, Position, Scope, Shared, AST};

type SharedModule = Shared<Module>;
use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The behaviour API version this engine provides; a library's manifest `api` must equal it.
pub const API_VERSION: u32 = 1;

/// A library folder's `library.toml`.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub name: String,
    pub version: String,
    /// the behaviour API version the library is written for
    pub api: u32,
    #[serde(default)]
    pub description: Option<String>,
}

pub(crate) struct ConfinedResolver {
    pub(crate) session: Arc<Session>,
    /// canonical roots, in search order
    pub(crate) roots: Vec<PathBuf>,
    /// search folders that do not exist or are not folders (named in the "cannot find library" error, so
    /// that a missing stdlib or a mistyped --lib-path shows)
    missing_roots: Vec<PathBuf>,
    cache: Mutex<BTreeMap<String, (AST, SharedModule)>>,
    stack: Mutex<Vec<String>>,
}

impl ConfinedResolver {
    pub(crate) fn new(
        session: Arc<Session>,
        roots: Vec<PathBuf>,
        missing_roots: Vec<PathBuf>,
    ) -> Self {
        ConfinedResolver {
            session,
            roots,
            missing_roots,
            cache: Mutex::new(BTreeMap::new()),
            stack: Mutex::new(Vec::new()),
        }
    }

    fn fail(&self, err: ScriptError) -> Box<EvalAltResult> {
        let msg = err.message.clone();
        self.session.set_import_error(err);
        EvalAltResult::ErrorRuntime(Dynamic::from(msg), Position::NONE).into()
    }

    /// Where `import "<name>"` is written (the first such statement in any loaded source).
    fn import_origin(&self, name: &str) -> Origin {
        self.session
            .find_import(name)
            .unwrap_or_else(|| Origin::new(self.session.main_file.clone(), 0, 0))
    }

    /// A file beside the behaviour itself (a local import, not a library folder).
    fn is_local(&self, path: &Path) -> bool {
        let main_dir = self
            .session
            .main_file
            .canonicalize()
            .ok()
            .and_then(|m| m.parent().map(Path::to_path_buf));
        main_dir.is_some() && path.parent().map(Path::to_path_buf) == main_dir
    }

    fn locate(&self, name: &str) -> Result<(PathBuf, Option<(PathBuf, Manifest)>), ScriptError> {
        let at = self.import_origin(name);
        let err = |msg: String| ScriptError::new(ScriptErrorKind::Import, at.clone(), msg);
        let rel = Path::new(name.strip_suffix(".rhai").unwrap_or(name));
        let plain = !name.is_empty()
            && !name.contains('\\')
            && rel.components().all(|c| matches!(c, Component::Normal(_)))
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "_-/.".contains(c));
        if !plain {
            return Err(err(format!(
                "import \"{name}\" escapes the search path: use a plain library name such as \"door_tools\" (no '..', no absolute path)"
            )));
        }
        for root in &self.roots {
            for candidate in [
                root.join(rel).with_extension("rhai"),
                root.join(rel).join("lib.rhai"),
            ] {
                if !candidate.is_file() {
                    continue;
                }
                let real = candidate
                    .canonicalize()
                    .map_err(|e| err(format!("cannot resolve {}: {e}", candidate.display())))?;
                // a behaviour never imports itself: `arm.rhai` importing "arm" means the library
                if self
                    .session
                    .main_file
                    .canonicalize()
                    .is_ok_and(|m| m == real)
                {
                    continue;
                }
                if !real.starts_with(root) {
                    return Err(err(format!(
                        "import \"{name}\" escapes the search path: {} leads to {} outside {}",
                        candidate.display(),
                        real.display(),
                        root.display()
                    )));
                }
                let manifest_path = real
                    .parent()
                    .map(|d| d.join("library.toml"))
                    .filter(|m| m.starts_with(root) && m.is_file());
                let manifest = match manifest_path {
                    None => None,
                    Some(mp) => {
                        let text = std::fs::read_to_string(&mp)
                            .map_err(|e| err(format!("cannot read {}: {e}", mp.display())))?;
                        let m: Manifest = toml::from_str(&text).map_err(|e| {
                            err(format!(
                                "bad library manifest {}: {}",
                                mp.display(),
                                e.message()
                            ))
                        })?;
                        if m.api != API_VERSION {
                            return Err(err(format!(
                                "library '{}' {} ({}) needs behaviour API {}; this wbmpc provides API {API_VERSION}",
                                m.name,
                                m.version,
                                mp.display(),
                                m.api
                            )));
                        }
                        Some((mp, m))
                    }
                };
                return Ok((real, manifest));
            }
        }
        let list = |dirs: &[PathBuf]| {
            dirs.iter()
                .map(|r| r.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut parts = Vec::new();
        if !self.roots.is_empty() {
            parts.push(format!("searched {}", list(&self.roots)));
        }
        if !self.missing_roots.is_empty() {
            parts.push(format!(
                "these search folders do not exist or are not folders: {}",
                list(&self.missing_roots)
            ));
        }
        Err(err(format!(
            "cannot find library \"{name}\" ({})",
            parts.join("; ")
        )))
    }

    fn load(&self, engine: &Engine, name: &str) -> Result<(AST, SharedModule), Box<EvalAltResult>> {
        if let Some(hit) = self
            .cache
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(name)
        {
            return Ok(hit.clone());
        }
        {
            let mut stack = self.stack.lock().unwrap_or_else(|e| e.into_inner());
            if stack.iter().any(|s| s == name) {
                let cycle = format!("{} -> {name}", stack.join(" -> "));
                drop(stack);
                let at = self.import_origin(name);
                return Err(self.fail(ScriptError::new(
                    ScriptErrorKind::Import,
                    at,
                    format!("import cycle: {cycle}"),
                )));
            }
            stack.push(name.to_string());
        }
        let result = self.load_uncached(engine, name);
        self.stack
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .retain(|s| s != name);
        let (ast, module) = result?;
        self.cache
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(name.to_string(), (ast.clone(), module.clone()));
        Ok((ast, module))
    }

    fn load_uncached(
        &self,
        engine: &Engine,
        name: &str,
    ) -> Result<(AST, SharedModule), Box<EvalAltResult>> {
        let (path, manifest) = self.locate(name).map_err(|e| self.fail(e))?;
        let text =
            std::fs::read_to_string(&path).map_err(|e| self.fail(ScriptError::io(&path, &e)))?;
        let id = path.display().to_string();
        self.session.add_source(&path, &text);
        if let Some((mp, _)) = &manifest {
            if let Ok(t) = std::fs::read_to_string(mp) {
                self.session.add_file(mp, &t);
            }
        }
        let mut ast = engine
            .compile(&text)
            .map_err(|e| self.fail(parse_error(&path, &e)))?;
        ast.set_source(id.as_str());
        let functions = ast.iter_functions().map(|f| f.name.to_string()).collect();
        self.session.add_library(name, functions);
        if manifest.is_none() && !self.is_local(&path) {
            let folder = path.parent().unwrap_or(Path::new("."));
            let message = format!(
                "library \"{name}\" ({}) has no library.toml in {}: add one with name, version and api = {API_VERSION}, so that an engine with another behaviour API refuses it instead of failing inside it",
                path.display(),
                folder.display()
            );
            tracing::warn!("{message}");
            self.session.warn(message);
        }
        let mut module = Module::eval_ast_as_new(Scope::new(), &ast, engine).map_err(|e| {
            let err = self
                .session
                .take_import_error()
                .unwrap_or_else(|| self.session.convert(&e, &path));
            self.fail(err.with_context(format!("while loading library \"{name}\"")))
        })?;
        module.set_id(id.as_str());
        Ok((ast, module.into()))
    }
}

impl ModuleResolver for ConfinedResolver {
    fn resolve(
        &self,
        engine: &Engine,
        _source: Option<&str>,
        path: &str,
        _pos: Position,
    ) -> Result<SharedModule, Box<EvalAltResult>> {
        self.load(engine, path).map(|(_, m)| m)
    }
    fn resolve_ast(
        &self,
        engine: &Engine,
        _source: Option<&str>,
        path: &str,
        _pos: Position,
    ) -> Option<Result<AST, Box<EvalAltResult>>> {
        Some(self.load(engine, path).map(|(a, _)| a))
    }
}
