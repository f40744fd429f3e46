//! `PlanWatcher`: hot reload. Watches the folders of a behaviour and its imports (editors save by
//! writing a temp file and renaming it, so files themselves are not watched) and the library roots,
//! recompiles after a change settles, and sends `Ok(plan)` or `Err(error)` to the run loop. Nothing
//! here touches the running plan: the run loop decides to swap, and a broken edit only gives an `Err`.
use crate::compile::BehaviourEngine;
use crate::error::{Origin, ScriptError, ScriptErrorKind};
use crate::plan::Plan;
use notify::{EventKind, RecursiveMode, Watcher};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::thread::JoinHandle;
use std::time::Duration;

/// What the watcher delivers after each effective change.
pub type WatchEvent = Result<Plan, ScriptError>;

enum Msg {
    Fs(notify::Result<notify::Event>),
    Stop,
}

/// Watches a behaviour; dropping it stops the watcher thread.
pub struct PlanWatcher {
    tx: Sender<Msg>,
    thread: Option<JoinHandle<()>>,
    files: Vec<PathBuf>,
    folders: Vec<PathBuf>,
}

/// Changes closer together than this are one edit.
const SETTLE: Duration = Duration::from_millis(80);

fn canonical(p: &Path) -> PathBuf {
    p.canonicalize().unwrap_or_else(|_| p.to_path_buf())
}

fn io_error(at: &Path, msg: String) -> ScriptError {
    ScriptError::new(ScriptErrorKind::Io, Origin::new(at, 0, 0), msg)
}

/// Is this event about one of our files (or, after a failed compile, any script or manifest: a
/// library created to fix a missing import)?
fn relevant(ev: &notify::Event, files: &BTreeSet<PathBuf>, after_error: bool) -> bool {
    matches!(
        ev.kind,
        EventKind::Create(_) | EventKind::Modify(_) | EventKind::Remove(_) | EventKind::Any
    ) && ev.paths.iter().any(|p| {
        files.contains(p)
            || files.contains(&canonical(p))
            || (after_error && p.extension().is_some_and(|e| e == "rhai" || e == "toml"))
    })
}

impl PlanWatcher {
    /// The files of the plan watched at the start (the behaviour, then its imports).
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
    /// The folders watched at the start (those of the files, and the library roots).
    pub fn folders(&self) -> &[PathBuf] {
        &self.folders
    }

    /// Watch the files of `plan` (compiled from `plan.files()[0]`). Plans identical to the last one
    /// delivered (same content hash) are not sent again, unless a failed compile came between: an
    /// edit that undoes a broken one is delivered, so that the run can say it is fixed.
    pub fn start(
        engine: BehaviourEngine,
        plan: &Plan,
    ) -> Result<(PlanWatcher, Receiver<WatchEvent>), ScriptError> {
        let main = plan.files().first().cloned().ok_or_else(|| {
            io_error(
                Path::new("<plan>"),
                "the plan has no source file to watch".into(),
            )
        })?;
        let (tx, rx) = mpsc::channel::<Msg>();
        let (out_tx, out_rx) = mpsc::channel::<WatchEvent>();
        let fs_tx = tx.clone();
        let mut watcher = notify::recommended_watcher(move |ev| {
            let _ = fs_tx.send(Msg::Fs(ev));
        })
        .map_err(|e| io_error(&main, format!("cannot watch for edits: {e}")))?;
        let mut files: BTreeSet<PathBuf> = plan.files().iter().map(|f| canonical(f)).collect();
        let mut dirs: BTreeSet<PathBuf> = BTreeSet::new();
        let mut to_watch: Vec<PathBuf> = files
            .iter()
            .filter_map(|f| f.parent().map(Path::to_path_buf))
            .collect();
        to_watch.extend(
            engine
                .context()
                .search_path
                .iter()
                .filter(|p| p.is_dir())
                .map(|p| canonical(p)),
        );
        for d in to_watch {
            if dirs.insert(d.clone()) {
                watcher
                    .watch(&d, RecursiveMode::NonRecursive)
                    .map_err(|e| io_error(&d, format!("cannot watch folder: {e}")))?;
            }
        }
        let mut last_version = plan.version();
        let main_path = main.clone();
        let watched_files: Vec<PathBuf> = plan.files().to_vec();
        let watched_folders: Vec<PathBuf> = dirs.iter().cloned().collect();
        let thread = std::thread::Builder::new()
            .name("behaviour-watch".into())
            .spawn(move || {
                let mut after_error = false;
                loop {
                    let hit = match rx.recv() {
                        Err(_) | Ok(Msg::Stop) => return,
                        Ok(Msg::Fs(Ok(ev))) => relevant(&ev, &files, after_error),
                        Ok(Msg::Fs(Err(_))) => false,
                    };
                    if !hit {
                        continue;
                    }
                    // let the edit settle (an editor's save is several events)
                    loop {
                        match rx.recv_timeout(SETTLE) {
                            Ok(Msg::Stop) | Err(RecvTimeoutError::Disconnected) => return,
                            Ok(_) => continue,
                            Err(RecvTimeoutError::Timeout) => break,
                        }
                    }
                    let result = engine.compile_file(&main_path);
                    let was_broken = after_error;
                    after_error = result.is_err();
                    if let Ok(p) = &result {
                        if p.version() == last_version && !was_broken {
                            continue;
                        }
                        last_version = p.version();
                        files = p.files().iter().map(|f| canonical(f)).collect();
                        for f in &files {
                            if let Some(d) = f.parent() {
                                if dirs.insert(d.to_path_buf()) {
                                    let _ = watcher.watch(d, RecursiveMode::NonRecursive);
                                }
                            }
                        }
                    }
                    if out_tx.send(result).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| io_error(&main, format!("cannot start the watcher thread: {e}")))?;
        Ok((
            PlanWatcher {
                tx,
                thread: Some(thread),
                files: watched_files,
                folders: watched_folders,
            },
            out_rx,
        ))
    }
}

impl Drop for PlanWatcher {
    fn drop(&mut self) {
        let _ = self.tx.send(Msg::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
