//! The simulator's process: spawned with piped stdio, a reader thread turning its stdout into frames (so every
//! reply can have a deadline), a second thread keeping the tail of its stderr for crash reports. A hung child is
//! killed by its pid and reaped; `Drop` asks it to close, then kills it, so nothing outlives the backend.
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command as ProcessCommand, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::protocol::{read_frames, Reply, Request};
use crate::backend::SimError;

const STDERR_LINES: usize = 40;

pub(super) struct ChildProcess {
    child: Child,
    pid: u32,
    stdin: Option<ChildStdin>,
    frames: Receiver<Result<Vec<u8>, String>>,
    stderr_tail: Arc<Mutex<VecDeque<String>>>,
    stderr_thread: Option<JoinHandle<()>>,
    /// set once the child is gone or unusable; every later call returns this reason
    failed: Option<String>,
    send_buf: Vec<u8>,
}

impl ChildProcess {
    /// Start `cmd` (its stdio is piped here) and the two threads that read its output.
    pub(super) fn spawn(
        mut cmd: ProcessCommand,
        python: &Path,
        sim_dir: &Path,
    ) -> Result<ChildProcess, SimError> {
        cmd.stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        // its own process group: a Ctrl-C in the terminal reaches the engine only, which brakes the
        // robot through this child before closing it (the child exits when its input closes)
        #[cfg(unix)]
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        let mut child = cmd.spawn().map_err(|e| {
            SimError::Start(format!(
                "cannot run python '{}': {e}; fix: install Python 3.11 and run 'bash {}/setup_venv.sh'",
                python.display(),
                sim_dir.display()
            ))
        })?;
        let pid = child.id();
        let stdin = child.stdin.take();
        let stdout = child.stdout.take().expect("stdout was piped");
        let stderr = child.stderr.take().expect("stderr was piped");
        let (tx, frames) = mpsc::channel();
        let stderr_tail = Arc::new(Mutex::new(VecDeque::with_capacity(STDERR_LINES)));
        let mut proc = ChildProcess {
            child,
            pid,
            stdin,
            frames,
            stderr_tail: Arc::clone(&stderr_tail),
            stderr_thread: None,
            failed: None,
            send_buf: Vec::with_capacity(4096),
        };
        // on an error below, dropping `proc` kills the child
        std::thread::Builder::new()
            .name(format!("pybullet-{pid}-stdout"))
            .spawn(move || read_frames(stdout, tx))
            .map_err(|e| SimError::Start(format!("cannot start the reader thread: {e}")))?;
        proc.stderr_thread = Some(
            std::thread::Builder::new()
                .name(format!("pybullet-{pid}-stderr"))
                .spawn(move || keep_tail(stderr, stderr_tail))
                .map_err(|e| SimError::Start(format!("cannot start the stderr thread: {e}")))?,
        );
        Ok(proc)
    }

    pub(super) fn pid(&self) -> u32 {
        self.pid
    }

    pub(super) fn send(&mut self, msg: &Request) -> Result<(), SimError> {
        if let Some(reason) = &self.failed {
            return Err(SimError::Protocol(format!(
                "the simulator is no longer usable: {reason}"
            )));
        }
        self.send_buf.clear();
        self.send_buf.extend_from_slice(&[0; 4]);
        serde_json::to_writer(&mut self.send_buf, msg)
            .map_err(|e| SimError::Protocol(format!("encode: {e}")))?;
        let n = (self.send_buf.len() - 4) as u32;
        self.send_buf[..4].copy_from_slice(&n.to_le_bytes());
        let Some(stdin) = self.stdin.as_mut() else {
            return Err(SimError::Protocol("the simulator's input is closed".into()));
        };
        let res = stdin.write_all(&self.send_buf).and_then(|_| stdin.flush());
        if res.is_err() {
            // the child is gone (broken pipe): report it like a crash
            return Err(self.crashed());
        }
        Ok(())
    }

    pub(super) fn receive(&mut self, deadline: Duration) -> Result<Reply, SimError> {
        if let Some(reason) = &self.failed {
            return Err(SimError::Protocol(format!(
                "the simulator is no longer usable: {reason}"
            )));
        }
        match self.frames.recv_timeout(deadline) {
            Ok(Ok(bytes)) => serde_json::from_slice(&bytes).map_err(|e| {
                let reason = format!("bad frame from the simulator: {e}");
                self.failed = Some(reason.clone());
                self.kill();
                SimError::Protocol(reason)
            }),
            Ok(Err(_)) | Err(RecvTimeoutError::Disconnected) => Err(self.crashed()),
            Err(RecvTimeoutError::Timeout) => {
                self.kill();
                let ms = deadline.as_millis() as u64;
                self.failed = Some(format!("no reply within {ms} ms"));
                Err(SimError::Timeout {
                    deadline_ms: ms,
                    pid: self.pid,
                })
            }
        }
    }

    /// The child closed its output: wait for its exit status (killing it after 2 s) and collect its stderr tail.
    fn crashed(&mut self) -> SimError {
        let t0 = Instant::now();
        let status = loop {
            match self.child.try_wait() {
                Ok(Some(st)) => break st.to_string(),
                Ok(None) if t0.elapsed() < Duration::from_secs(2) => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                Ok(None) => {
                    self.kill();
                    break "closed its output and was killed".to_string();
                }
                Err(e) => break format!("unknown status: {e}"),
            }
        };
        // the stderr thread ends at EOF once the child is gone
        if let Some(h) = self.stderr_thread.take() {
            let _ = h.join();
        }
        let tail = self
            .stderr_tail
            .lock()
            .map(|t| t.iter().cloned().collect::<Vec<_>>().join("\n"))
            .unwrap_or_default();
        self.failed = Some(format!("simulator exited ({status})"));
        SimError::Crashed {
            status,
            stderr_tail: tail,
        }
    }

    pub(super) fn kill(&mut self) {
        self.stdin.take();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for ChildProcess {
    fn drop(&mut self) {
        if self.failed.is_none() && self.stdin.is_some() {
            // polite first: a closed input makes the server exit by itself
            let _ = self.send(&Request::Close);
            self.stdin.take();
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_millis(500) {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        self.kill();
    }
}

fn keep_tail(stderr: impl Read, tail: Arc<Mutex<VecDeque<String>>>) {
    let reader = BufReader::new(stderr);
    for line in reader.split(b'\n') {
        let Ok(line) = line else { return };
        let text = String::from_utf8_lossy(&line).trim_end().to_string();
        if let Ok(mut t) = tail.lock() {
            if t.len() == STDERR_LINES {
                t.pop_front();
            }
            t.push_back(text);
        }
    }
}
