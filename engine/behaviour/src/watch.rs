//! `PlanWatcher`: hot reload. Watches the folders of a behaviour and its imports (editors save by
//! writing a temp file and renaming it, so files themselves are not watched), recompiles after a
//! change settles, and sends `Ok(plan)` or `Err(error)` to the run loop. Nothing here touches the
//! running plan: the run loop decides to swap, and a broken edit only produces an `Err`.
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
}

/// Changes closer together than this are one edit.
const SETTLE: Duration = Duration::from_millis(80);

fn canonical(p: &Path) -> PathBuf {
    p.canonicalize().unwrap_or_else(|_| p.to_path_buf())
}

impl PlanWatcher {
    /// Watch the files of `plan` (compiled from `plan.files()[0]`). Plans identical to the last one
    /// delivered (same content hash) are not sent again.
    pub fn start(
        engine: BehaviourEngine,
        plan: &Plan,
    ) -> Result<(PlanWatcher, Receiver<WatchEvent>), ScriptError> {
        let main = plan.files().first().cloned().ok_or_else(|| {
            ScriptError::new(
                ScriptErrorKind::Io,
                Origin::new("<plan>", 0, 0),
                "the plan has no source file to watch",
            )
        })?;
        let (tx, rx) = mpsc::channel::<Msg>();
        let (out_tx, out_rx) = mpsc::channel::<WatchEvent>();
        let fs_tx = tx.clone();
        let mut watcher = notify::recommended_watcher(move |ev| {
            let _ = fs_tx.send(Msg::Fs(ev));
        })
        .map_err(|e| {
            ScriptError::new(
                ScriptErrorKind::Io,
                Origin::new(&main, 0, 0),
                format!("cannot watch for edits: {e}"),
            )
        })?;
        let mut files: BTreeSet<PathBuf> = plan.files().iter().map(|f| canonical(f)).collect();
        let mut dirs: BTreeSet<PathBuf> = BTreeSet::new();
        for f in &files {
            if let Some(d) = f.parent() {
                if dirs.insert(d.to_path_buf()) {
                    watcher.watch(d, RecursiveMode::NonRecursive).map_err(|e| {
                        ScriptError::new(
                            ScriptErrorKind::Io,
                            Origin::new(d, 0, 0),
                            format!("cannot watch folder: {e}"),
                        )
                    })?;
                }
            }
        }
        let mut last_version = plan.version();
        let main_path = main.clone();
        let thread = std::thread::Builder::new()
            .name("behaviour-watch".into())
            .spawn(move || {
                let relevant = |ev: &notify::Event, files: &BTreeSet<PathBuf>| {
                    matches!(
                        ev.kind,
                        EventKind::Create(_)
                            | EventKind::Modify(_)
                            | EventKind::Remove(_)
                            | EventKind::Any
                    ) && ev
                        .paths
                        .iter()
                        .any(|p| files.contains(p) || files.contains(&canonical(p)))
                };
                loop {
                    let msg = match rx.recv() {
                        Ok(m) => m,
                        Err(_) => return,
                    };
                    let hit = match msg {
                        Msg::Stop => return,
                        Msg::Fs(Ok(ev)) => relevant(&ev, &files),
                        Msg::Fs(Err(_)) => false,
                    };
                    if !hit {
                        continue;
                    }
                    // let the edit settle (an editor's save is several events)
                    loop {
                        match rx.recv_timeout(SETTLE) {
                            Ok(Msg::Stop) => return,
                            Ok(_) => continue,
                            Err(RecvTimeoutError::Timeout) => break,
                            Err(RecvTimeoutError::Disconnected) => return,
                        }
                    }
                    let result = engine.compile_file(&main_path);
                    if let Ok(p) = &result {
                        if p.version() == last_version {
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
            .map_err(|e| {
                ScriptError::new(
                    ScriptErrorKind::Io,
                    Origin::new(&main, 0, 0),
                    format!("cannot start the watcher thread: {e}"),
                )
            })?;
        Ok((
            PlanWatcher {
                tx,
                thread: Some(thread),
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
