//! `Session`: the state one compile shares between the script API, the import resolver and the
//! compiler (the context, the sources seen, a side channel for import errors, the wall-clock
//! deadline), and the translation of Rhai errors into `ScriptError`s that point at the script line.
use crate::context::ScriptContext;
use crate::error::{Origin, ScriptError, ScriptErrorKind};
use crate::suggest::did_you_mean;
use rhai::{Dynamic, EvalAltResult, NativeCallContext, ParseError, Position};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// What one compile knows and collects: the context, the sources seen (for positions, hashing and
/// watching), a side channel for import errors (Rhai flattens them) and the wall-clock deadline.
/// The Rhai engine of the compile carries it as its tag, where the script API finds it.
pub(crate) struct Session {
    pub(crate) ctx: ScriptContext,
    pub(crate) main_file: PathBuf,
    pub(crate) world_joints: Vec<(String, f64)>,
    /// the script API's function names, for "did you mean" on a call to an unknown function
    api_functions: &'static [String],
    texts: Mutex<BTreeMap<String, String>>,
    files: Mutex<Vec<(PathBuf, String)>>,
    import_error: Mutex<Option<ScriptError>>,
    deadline: Mutex<Instant>,
    /// per imported library (its import name): the functions it defines, for "did you mean"
    libraries: Mutex<Vec<(String, Vec<String>)>>,
    /// what the compile warns about (a library without a manifest); the plan carries them
    warnings: Mutex<Vec<String>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Session {
    pub(crate) fn new(
        ctx: ScriptContext,
        main_file: &Path,
        api_functions: &'static [String],
    ) -> Arc<Session> {
        Arc::new(Session {
            world_joints: ctx.world.initial_joints(),
            ctx,
            main_file: main_file.to_path_buf(),
            api_functions,
            texts: Mutex::new(BTreeMap::new()),
            files: Mutex::new(Vec::new()),
            import_error: Mutex::new(None),
            deadline: Mutex::new(Instant::now()),
            libraries: Mutex::new(Vec::new()),
            warnings: Mutex::new(Vec::new()),
        })
    }

    /// The session of the compile running the calling script (the engine's tag).
    pub(crate) fn of(ctx: &NativeCallContext) -> Result<Arc<Session>, Box<EvalAltResult>> {
        ctx.tag()
            .and_then(|t| t.read_lock::<Arc<Session>>().map(|s| Arc::clone(&s)))
            .ok_or_else(|| {
                EvalAltResult::ErrorRuntime(
                    Dynamic::from("internal error: the engine has no behaviour session"),
                    Position::NONE,
                )
                .into()
            })
    }

    /// Where the calling script function was called (file, line, column).
    pub(crate) fn origin(&self, ctx: &NativeCallContext) -> Origin {
        let pos = ctx.call_position();
        let file = ctx
            .call_source()
            .map(PathBuf::from)
            .unwrap_or_else(|| self.main_file.clone());
        Origin::new(file, pos.line().unwrap_or(0), pos.position().unwrap_or(0))
    }

    pub(crate) fn add_source(&self, path: &Path, text: &str) {
        lock(&self.texts).insert(path.display().to_string(), text.to_string());
        self.add_file(path, text);
    }
    pub(crate) fn add_file(&self, path: &Path, text: &str) {
        let mut files = lock(&self.files);
        if !files.iter().any(|(p, _)| p == path) {
            files.push((path.to_path_buf(), text.to_string()));
        }
    }
    pub(crate) fn set_import_error(&self, err: ScriptError) {
        let mut slot = lock(&self.import_error);
        // the innermost failure is the one to report
        if slot.is_none() {
            *slot = Some(err);
        }
    }
    pub(crate) fn take_import_error(&self) -> Option<ScriptError> {
        lock(&self.import_error).take()
    }
    /// Every file read so far (the behaviour first), with its text.
    pub(crate) fn files(&self) -> Vec<(PathBuf, String)> {
        lock(&self.files).clone()
    }
    /// Record the functions library `name` defines.
    pub(crate) fn add_library(&self, name: &str, functions: Vec<String>) {
        lock(&self.libraries).push((name.to_string(), functions));
    }
    /// Record a warning (logged once by the compile, carried by the plan).
    pub(crate) fn warn(&self, message: String) {
        let mut w = lock(&self.warnings);
        if !w.contains(&message) {
            w.push(message);
        }
    }
    pub(crate) fn warnings(&self) -> Vec<String> {
        lock(&self.warnings).clone()
    }
    /// The library imported `as alias` in any source loaded so far, and the functions it defines.
    fn library_of_alias(&self, alias: &str) -> Option<(String, Vec<String>)> {
        let texts = lock(&self.texts);
        let name = texts.values().find_map(|t| imported_as(t, alias))?;
        let libs = lock(&self.libraries);
        let functions = libs.iter().find(|(n, _)| *n == name)?.1.clone();
        Some((name, functions))
    }
    /// Start the wall-clock budget of the next run.
    pub(crate) fn arm_deadline(&self) {
        *lock(&self.deadline) = Instant::now() + self.ctx.limits.max_wall_clock;
    }
    /// Whether the armed wall-clock budget is spent (polled from Rhai's progress callback).
    pub(crate) fn deadline_passed(&self) -> bool {
        Instant::now() > *lock(&self.deadline)
    }

    /// Where `key:` is written in the map literal that follows `origin` (the `stage(` call).
    pub(crate) fn find_key(&self, origin: &Origin, key: &str) -> Option<Origin> {
        let texts = lock(&self.texts);
        let text = texts.get(&origin.file.display().to_string())?;
        let start = offset_of(text, origin.line, origin.col)?;
        let at = key_in_map_literal(text, start, key)?;
        let (line, col) = line_col(text, at);
        Some(Origin::new(origin.file.clone(), line, col))
    }

    /// Where `import "name"` is written, in any source loaded so far.
    pub(crate) fn find_import(&self, name: &str) -> Option<Origin> {
        let texts = lock(&self.texts);
        let main = self.main_file.display().to_string();
        let order = std::iter::once(main.as_str())
            .chain(texts.keys().map(|k| k.as_str()).filter(|k| *k != main));
        for file in order {
            let Some(text) = texts.get(file) else {
                continue;
            };
            for quote in ['"', '\''] {
                let mut from = 0;
                while let Some(found) = text[from..].find("import") {
                    let at = from + found;
                    let rest = text[at + 6..].trim_start();
                    if rest.starts_with(&format!("{quote}{name}{quote}")) {
                        let (line, col) = line_col(text, at);
                        return Some(Origin::new(file, line, col));
                    }
                    from = at + 6;
                }
            }
        }
        None
    }

    /// A Rhai error as a `ScriptError`, following calls into library functions to the innermost
    /// position (the outer calls become context).
    pub(crate) fn convert(&self, err: &EvalAltResult, file: &Path) -> ScriptError {
        let mut calls = Vec::new();
        let mut cur = err;
        let mut src = file.to_path_buf();
        loop {
            match cur {
                EvalAltResult::ErrorInFunctionCall(name, fsrc, inner, pos) => {
                    calls.push(format!("in '{name}' called at {}", pos_origin(&src, *pos)));
                    if !fsrc.is_empty() {
                        src = PathBuf::from(fsrc);
                    }
                    cur = inner;
                }
                EvalAltResult::ErrorInModule(path, inner, pos) => {
                    calls.push(format!(
                        "in library \"{path}\" imported at {}",
                        pos_origin(&src, *pos)
                    ));
                    cur = inner;
                }
                _ => break,
            }
        }
        calls.reverse();
        let limits = &self.ctx.limits;
        let pos = cur.position();
        let (kind, message) = match cur {
            EvalAltResult::ErrorParsing(t, _) => (ScriptErrorKind::Syntax, t.to_string()),
            EvalAltResult::ErrorRuntime(v, _) => (ScriptErrorKind::Runtime, v.to_string()),
            EvalAltResult::ErrorTooManyOperations(_) => (
                ScriptErrorKind::Budget,
                format!(
                    "script stopped after {} operations (its budget): an endless loop?",
                    limits.max_operations
                ),
            ),
            EvalAltResult::ErrorTerminated(..) => (
                ScriptErrorKind::Budget,
                format!(
                    "script stopped after its wall-clock budget of {} s: an endless loop?",
                    limits.max_wall_clock.as_secs_f64()
                ),
            ),
            EvalAltResult::ErrorStackOverflow(_) => (
                ScriptErrorKind::Budget,
                format!(
                    "calls nested deeper than {} levels (endless recursion?)",
                    limits.max_call_levels
                ),
            ),
            EvalAltResult::ErrorDataTooLarge(what, _) => (
                ScriptErrorKind::Budget,
                format!("{what} is over its size limit"),
            ),
            EvalAltResult::ErrorTooManyModules(_) => (
                ScriptErrorKind::Budget,
                format!("more than {} imports", limits.max_modules),
            ),
            EvalAltResult::ErrorVariableNotFound(name, _) => (
                ScriptErrorKind::Runtime,
                format!("unknown variable '{name}' (declare it with let or const)"),
            ),
            EvalAltResult::ErrorFunctionNotFound(sig, _) => {
                let name = sig.split([' ', '(']).next().unwrap_or(sig);
                let hint = match name.rsplit_once("::") {
                    // a library function: the functions of the library imported under that alias
                    Some((alias, f)) => match self.library_of_alias(alias) {
                        Some((library, functions)) if functions.iter().any(|n| n == f) => {
                            format!(" (library \"{library}\" has {f}, with other arguments)")
                        }
                        Some((library, functions)) => {
                            let hint = did_you_mean(f, functions.iter().map(|s| s.as_str()));
                            match hint.strip_prefix(" (did you mean '") {
                                Some(rest) => format!(" (did you mean '{alias}::{rest}"),
                                None => {
                                    let mut known = functions.clone();
                                    known.sort();
                                    format!(
                                        " (library \"{library}\" has {})",
                                        if known.is_empty() {
                                            "no functions".to_string()
                                        } else {
                                            known.join(", ")
                                        }
                                    )
                                }
                            }
                        }
                        None => String::new(),
                    },
                    None if self.api_functions.iter().any(|n| n == name) => String::new(),
                    None => did_you_mean(name, self.api_functions.iter().map(|s| s.as_str())),
                };
                (ScriptErrorKind::Runtime, format!("no function {sig}{hint}"))
            }
            other => {
                let text = other.to_string();
                let text = match text.rfind(" (line ") {
                    Some(i) if text.ends_with(')') => text[..i].to_string(),
                    _ => text,
                };
                (ScriptErrorKind::Runtime, text)
            }
        };
        let mut out = ScriptError::new(kind, pos_origin(&src, pos), message);
        out.context = calls;
        out
    }
}

/// The library name of `import "name" as alias` in `text`, if the script has that statement.
fn imported_as(text: &str, alias: &str) -> Option<String> {
    for (at, _) in text.match_indices("import") {
        let rest = text[at + "import".len()..].trim_start();
        let Some(rest) = rest.strip_prefix('"') else {
            continue;
        };
        let Some(end) = rest.find('"') else {
            continue;
        };
        let (name, rest) = (&rest[..end], rest[end + 1..].trim_start());
        let Some(rest) = rest.strip_prefix("as") else {
            continue;
        };
        let ident: String = rest
            .trim_start()
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        if ident == alias {
            return Some(name.to_string());
        }
    }
    None
}

/// The byte offset of `key:` among the top-level keys of the map literal `#{ ... }` that follows
/// `start` in the same statement (None when the map is not written there, e.g. built by a function).
/// Skips strings, characters and comments, and keys of nested maps.
fn key_in_map_literal(text: &str, start: usize, key: &str) -> Option<usize> {
    let b = text.as_bytes();
    let mut i = start;
    let mut depth = 0usize;
    while i < b.len() {
        let c = b[i];
        match c {
            b'"' | b'\'' | b'`' => {
                // a quoted key at the top level: "duraton": ...
                let q = c;
                let s0 = i + 1;
                i += 1;
                while i < b.len() && b[i] != q {
                    i += if b[i] == b'\\' { 2 } else { 1 };
                }
                if depth == 1 && q == b'"' && i <= b.len() && &text[s0..i.min(b.len())] == key {
                    let mut j = i + 1;
                    while j < b.len() && (b[j] == b' ' || b[j] == b'\t') {
                        j += 1;
                    }
                    if b.get(j) == Some(&b':') {
                        return Some(s0 - 1);
                    }
                }
                i += 1;
                continue;
            }
            b'/' if b.get(i + 1) == Some(&b'/') => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            b'/' if b.get(i + 1) == Some(&b'*') => {
                i += 2;
                while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                    i += 1;
                }
                i += 2;
                continue;
            }
            b';' if depth == 0 => return None,
            b'#' if b.get(i + 1) == Some(&b'{') => {
                depth += 1;
                i += 2;
                continue;
            }
            b'{' | b'[' | b'(' if depth > 0 => depth += 1,
            b'}' | b']' | b')' if depth > 0 => {
                depth -= 1;
                if depth == 0 {
                    return None;
                }
            }
            _ if depth == 1 && is_ident(c) && (i == 0 || !is_ident(b[i - 1])) => {
                let mut j = i;
                while j < b.len() && is_ident(b[j]) {
                    j += 1;
                }
                if &text[i..j] == key {
                    let mut k = j;
                    while k < b.len() && (b[k] == b' ' || b[k] == b'\t') {
                        k += 1;
                    }
                    if b.get(k) == Some(&b':') && b.get(k + 1) != Some(&b':') {
                        return Some(i);
                    }
                }
                i = j;
                continue;
            }
            _ => {}
        }
        i += 1;
    }
    None
}

fn is_ident(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_'
}

fn offset_of(text: &str, line: usize, col: usize) -> Option<usize> {
    if line == 0 {
        return Some(0);
    }
    let mut off = 0;
    for (i, l) in text.split_inclusive('\n').enumerate() {
        if i + 1 == line {
            let col_off: usize = l
                .chars()
                .take(col.saturating_sub(1))
                .map(|c| c.len_utf8())
                .sum();
            return Some(off + col_off);
        }
        off += l.len();
    }
    None
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rsplit('\n')
        .next()
        .map(|l| l.chars().count())
        .unwrap_or(0)
        + 1;
    (line, col)
}

fn pos_origin(file: &Path, pos: Position) -> Origin {
    Origin::new(file, pos.line().unwrap_or(0), pos.position().unwrap_or(0))
}

pub(crate) fn parse_error(file: &Path, e: &ParseError) -> ScriptError {
    ScriptError::new(
        ScriptErrorKind::Syntax,
        pos_origin(file, e.position()),
        e.err_type().to_string(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_and_positions_round_trip() {
        let text = "ab\ncdé f\n\nx";
        assert_eq!(line_col(text, 0), (1, 1));
        assert_eq!(line_col(text, 3), (2, 1));
        let off = offset_of(text, 2, 5).unwrap();
        assert_eq!(&text[off..off + 1], "f");
        assert_eq!(line_col(text, off), (2, 5));
        assert_eq!(offset_of(text, 9, 1), None);
    }

    #[test]
    fn keys_are_found_in_the_map_literal_of_the_call_only() {
        let text = "b.stage(\"a\", #{ tasks: [f(#{ duration: 1 })], // duration: no\n  \"duration\": 2 });\nb.stage(\"b\", #{ duration: 3 });";
        let at = key_in_map_literal(text, 0, "duration").unwrap();
        assert_eq!(line_col(text, at), (2, 3));
        assert_eq!(key_in_map_literal(text, 0, "tasks"), Some(16));
        // a map built elsewhere: nothing to point at in this statement
        assert_eq!(
            key_in_map_literal(
                "b.stage(\"a\", lib::m());\nb.stage(\"b\", #{ duration: 3 });",
                0,
                "duration"
            ),
            None
        );
    }
}
