//! Constant overrides (`wbmpc run --set NAME=VALUE`): a top-level `const` of the behaviour file
//! takes the given value instead of its own, with the type of the value it replaces (a float stays a
//! float: `--set OPEN_DEG=50` is 50.0). The script is not edited: every read of the constant in the
//! behaviour file's top level returns the override (a Rhai variable resolver), and constant folding is
//! off for such a compile so no read is folded away. Constants of imported libraries are not touched.
use rhai::{Dynamic, Engine, EvalAltResult, OptimizationLevel, Scope};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};

/// The overrides of one compile and which of them the script read.
pub(crate) struct Overrides {
    values: Arc<BTreeMap<String, String>>,
    read: Arc<Mutex<BTreeSet<String>>>,
}

impl Overrides {
    /// Install `values` (name -> value text) on `engine` for the script whose AST source is `main`.
    pub(crate) fn install(
        engine: &mut Engine,
        values: &BTreeMap<String, String>,
        main: String,
    ) -> Overrides {
        let o = Overrides {
            values: Arc::new(values.clone()),
            read: Arc::new(Mutex::new(BTreeSet::new())),
        };
        if values.is_empty() {
            return o;
        }
        engine.set_optimization_level(OptimizationLevel::None);
        let (values, read) = (o.values.clone(), o.read.clone());
        // Rhai marks on_var "volatile" (deprecated as a warning); it is the only hook that can answer a read
        #[allow(deprecated)]
        engine.on_var(move |name, _, ctx| {
            let Some(text) = values.get(name) else {
                return Ok(None);
            };
            // only the behaviour file's own top-level constants (not a `let` of that name, not a library's)
            if ctx.source() != Some(main.as_str()) || ctx.scope().is_constant(name) != Some(true) {
                return Ok(None);
            }
            let Some(current) = ctx.scope().get(name) else {
                return Ok(None);
            };
            let value = convert(name, text, current).map_err(|m| {
                Box::new(EvalAltResult::ErrorRuntime(m.into(), rhai::Position::NONE))
            })?;
            if let Ok(mut r) = read.lock() {
                r.insert(name.to_string());
            }
            Ok(Some(value))
        });
        o
    }

    /// After the script ran: an override that names no top-level constant of the script (it was
    /// never read, and `scope`, the script's top level, has no such constant) is an error.
    pub(crate) fn check_unused(&self, scope: &Scope) -> Result<(), String> {
        let read = self.read.lock().map(|r| r.clone()).unwrap_or_default();
        let constants: Vec<&str> = scope
            .iter_raw()
            .filter(|(_, is_const, _)| *is_const)
            .map(|(n, _, _)| n)
            .collect();
        for name in self.values.keys() {
            if !read.contains(name) && !constants.contains(&name.as_str()) {
                return Err(format!(
                    "--set {name}: the behaviour has no top-level constant {name} (its constants: {})",
                    if constants.is_empty() {
                        "none".to_string()
                    } else {
                        constants.join(", ")
                    }
                ));
            }
        }
        Ok(())
    }
}

/// `text` as a value of the type of `current`: float (an integer text too), integer, bool or string.
fn convert(name: &str, text: &str, current: &Dynamic) -> Result<Dynamic, String> {
    let bad = |what: &str| {
        format!("--set {name}={text}: {name} is {what} in the behaviour, and '{text}' is not")
    };
    if current.is::<f64>() {
        return match text.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Dynamic::from_float(v)),
            _ => Err(bad("a number")),
        };
    }
    if current.is::<i64>() {
        return text
            .trim()
            .parse::<i64>()
            .map(Dynamic::from_int)
            .map_err(|_| bad("an integer"));
    }
    if current.is::<bool>() {
        return text
            .trim()
            .parse::<bool>()
            .map(Dynamic::from_bool)
            .map_err(|_| bad("true or false"));
    }
    if current.is_string() {
        return Ok(Dynamic::from(text.to_string()));
    }
    Err(format!(
        "--set {name}: {name} is a {} in the behaviour; --set replaces numbers, integers, bools and strings",
        current.type_name()
    ))
}
