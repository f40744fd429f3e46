//! The script API: Rhai plugin modules, one per concept, whose functions check their arguments at
//! the call (so an error points at the script line) and whose doc comments, each with a ```rhai
//! example, are the reference `wbmpc doc` prints.
mod coerce;
mod conditions;
mod math;
mod stages;
mod tasks;
mod tracks;
mod world;

pub(crate) use coerce::type_of;
use rhai::{exported_module, Engine, Module, Shared};
use std::sync::OnceLock;

/// The API's sections in reference order: a title and the plugin module (built once).
fn sections() -> &'static [(&'static str, Shared<Module>)] {
    static SECTIONS: OnceLock<Vec<(&'static str, Shared<Module>)>> = OnceLock::new();
    SECTIONS.get_or_init(|| {
        vec![
            (
                "Numbers and vectors",
                exported_module!(math::vectors).into(),
            ),
            ("Rotations", exported_module!(math::rotations).into()),
            ("Poses", exported_module!(math::poses).into()),
            (
                "Frames and the robot",
                exported_module!(world::frames).into(),
            ),
            ("Tracks", exported_module!(tracks::tracks).into()),
            ("Tasks", exported_module!(tasks::tasks).into()),
            (
                "Conditions",
                exported_module!(conditions::conditions).into(),
            ),
            ("Events", exported_module!(stages::events).into()),
            (
                "Behaviours and stages",
                exported_module!(stages::stages).into(),
            ),
        ]
    })
}

/// Register every type and function of the behaviour API. The functions that need the compile's
/// `Session` find it in the engine's tag, which the caller sets.
pub(crate) fn register(engine: &mut Engine) {
    coerce::register_types(engine);
    for (_, module) in sections() {
        engine.register_global_module(module.clone());
    }
}

/// One function of the metadata of a section, as the reference shows it.
struct FnInfo {
    name: String,
    signature: String,
    comments: Vec<String>,
}

/// The functions of one plugin module, from Rhai's metadata (doc comments included).
fn section_functions(module: &Shared<Module>) -> Vec<FnInfo> {
    let mut engine = Engine::new_raw();
    coerce::register_types(&mut engine);
    engine.register_global_module(module.clone());
    let json = engine
        .gen_fn_metadata_to_json(false)
        .expect("Rhai's metadata serialises");
    let meta: serde_json::Value = serde_json::from_str(&json).expect("Rhai's metadata is JSON");
    let text = |v: &serde_json::Value, key: &str| v[key].as_str().unwrap_or("").to_string();
    let mut out: Vec<FnInfo> = meta["functions"]
        .as_array()
        .map(|fs| fs.as_slice())
        .unwrap_or_default()
        .iter()
        .map(|f| {
            let params: Vec<(String, String)> = f["params"]
                .as_array()
                .map(|ps| ps.as_slice())
                .unwrap_or_default()
                .iter()
                .map(|p| (text(p, "name"), script_type(&text(p, "type"))))
                .collect();
            let name = text(f, "name");
            FnInfo {
                signature: signature(&name, &params, &script_type(&text(f, "returnType"))),
                name,
                comments: f["docComments"]
                    .as_array()
                    .map(|c| c.as_slice())
                    .unwrap_or_default()
                    .iter()
                    .filter_map(|c| c.as_str().map(str::to_string))
                    .collect(),
            }
        })
        .collect();
    out.sort_by(|a, b| (&a.name, &a.signature).cmp(&(&b.name, &b.signature)));
    out
}

/// A Rust type of a plugin function as scripts name it ("" for any value).
fn script_type(rust: &str) -> String {
    let t = rust
        .trim()
        .trim_start_matches("&mut ")
        .trim_start_matches('&');
    let t = t
        .strip_prefix("Res<")
        .and_then(|t| t.strip_suffix('>'))
        .unwrap_or(t);
    match t {
        "Dynamic" | "?" | "()" => "",
        "f64" | "FLOAT" => "float",
        "i64" | "INT" => "int",
        "bool" => "bool",
        "ImmutableString" | "String" | "&str" | "str" => "string",
        "Array" => "array",
        "Map" => "map",
        other => other,
    }
    .to_string()
}

/// `name(a: T, b) -> R`, `T.prop -> R` for a property, `A + B -> R` for an operator.
fn signature(name: &str, params: &[(String, String)], ret: &str) -> String {
    let arrow = if ret.is_empty() {
        String::new()
    } else {
        format!(" -> {ret}")
    };
    let ty = |i: usize| {
        params
            .get(i)
            .map(|(n, t)| if t.is_empty() { n.clone() } else { t.clone() })
            .unwrap_or_default()
    };
    if let Some(prop) = name.strip_prefix("get$") {
        return format!("{}.{prop}{arrow}", ty(0));
    }
    if !name.starts_with(|c: char| c.is_alphabetic() || c == '_') {
        return match params.len() {
            1 => format!("{name}{}{arrow}", ty(0)),
            _ => format!("{} {name} {}{arrow}", ty(0), ty(1)),
        };
    }
    let args: Vec<String> = params
        .iter()
        .map(|(n, t)| {
            if t.is_empty() {
                n.clone()
            } else {
                format!("{n}: {t}")
            }
        })
        .collect();
    format!("{name}({}){arrow}", args.join(", "))
}

/// One entry of the script API reference: the signatures one doc comment describes, its text and
/// its examples.
#[derive(Clone, Debug, PartialEq)]
pub struct ApiDoc {
    pub section: &'static str,
    pub signatures: Vec<String>,
    pub doc: String,
    pub examples: Vec<String>,
}

/// A doc comment (`/// ...` lines as Rhai keeps them) split into its text and ```rhai examples.
fn split_comment(comment: &str) -> (String, Vec<String>) {
    let (mut text, mut examples) = (Vec::new(), Vec::new());
    let mut example: Option<Vec<&str>> = None;
    for line in comment.lines() {
        let line = line.trim_start().trim_start_matches("///");
        let line = line.strip_prefix(' ').unwrap_or(line);
        match (&mut example, line.trim()) {
            (None, "```rhai") => example = Some(Vec::new()),
            (Some(lines), "```") => {
                examples.push(lines.join("\n"));
                example = None;
            }
            (Some(lines), _) => lines.push(line),
            (None, "") => {}
            (None, t) => text.push(t),
        }
    }
    (text.join(" "), examples)
}

/// Every function of the script API with its doc and examples, by section: overloads that share a
/// doc comment (or have none beside a documented one of the same name) are one entry.
pub fn api_docs() -> Vec<ApiDoc> {
    let mut docs: Vec<ApiDoc> = Vec::new();
    for (section, module) in sections() {
        let functions = section_functions(module);
        let first = docs.len();
        let mut names: Vec<Vec<String>> = Vec::new();
        for f in functions.iter().filter(|f| !f.comments.is_empty()) {
            let (doc, examples) = split_comment(&f.comments.join("\n"));
            match docs[first..].iter().position(|d| d.doc == doc) {
                Some(i) => {
                    docs[first + i].signatures.push(f.signature.clone());
                    names[i].push(f.name.clone());
                }
                None => {
                    docs.push(ApiDoc {
                        section,
                        signatures: vec![f.signature.clone()],
                        doc,
                        examples,
                    });
                    names.push(vec![f.name.clone()]);
                }
            }
        }
        for f in functions.iter().filter(|f| f.comments.is_empty()) {
            match names.iter().position(|n| n.contains(&f.name)) {
                Some(i) => docs[first + i].signatures.push(f.signature.clone()),
                None => docs.push(ApiDoc {
                    section,
                    signatures: vec![f.signature.clone()],
                    doc: String::new(),
                    examples: Vec::new(),
                }),
            }
        }
    }
    for d in &mut docs {
        d.signatures.sort();
    }
    // per section: functions, then properties (`Type.name`), then operators, each alphabetically
    let kind = |d: &ApiDoc| {
        let s = d.signatures[0].trim_start_matches(|c: char| c.is_alphanumeric() || c == '_');
        match s.chars().next() {
            Some('(') => 0,
            Some('.') => 1,
            _ => 2,
        }
    };
    docs.sort_by(|a, b| {
        let order = |d: &ApiDoc| {
            let section = sections().iter().position(|(t, _)| *t == d.section);
            (section, kind(d), d.signatures[0].to_lowercase())
        };
        order(a).cmp(&order(b))
    });
    docs
}

/// The names of the script API's functions (not properties or operators), for "did you mean".
pub(crate) fn function_names() -> &'static [String] {
    static NAMES: OnceLock<Vec<String>> = OnceLock::new();
    NAMES.get_or_init(|| {
        let mut names: Vec<String> = sections()
            .iter()
            .flat_map(|(_, m)| section_functions(m))
            .map(|f| f.name)
            .filter(|n| n.starts_with(|c: char| c.is_alphabetic()) && !n.contains('$'))
            .collect();
        names.sort();
        names.dedup();
        names
    })
}

/// The script API as Markdown: every function with its doc and an example.
pub fn api_reference() -> String {
    let mut out = String::from(
        "# wbmpc behaviour API\n\nA behaviour script returns a `Behaviour` built with `behaviour(name)` and `b.stage(...)`. \
         Numbers may be ints or floats; units are SI (m, rad, s). Imports: `import \"name\" as lib;` resolves over the \
         behaviour's folder, --lib-path folders, WBMPC_BEHAVIOUR_PATH, then the project stdlib/.\n",
    );
    let mut section = "";
    for d in api_docs() {
        if d.section != section {
            section = d.section;
            out.push_str(&format!("\n## {section}\n\n"));
        }
        let sigs: Vec<String> = d.signatures.iter().map(|s| format!("`{s}`")).collect();
        out.push_str(&format!("- {}: {}\n", sigs.join(", "), d.doc));
        for e in &d.examples {
            out.push_str("  ```rhai\n");
            for line in e.lines() {
                out.push_str(&format!("  {line}\n"));
            }
            out.push_str("  ```\n");
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every function of the API is in the reference with a doc and an example, and the engine a
    /// compile uses has no function the reference leaves out.
    #[test]
    fn every_function_is_documented_with_an_example() {
        let docs = api_docs();
        let undocumented: Vec<&ApiDoc> = docs
            .iter()
            .filter(|d| d.doc.is_empty() || d.examples.is_empty())
            .collect();
        assert!(
            undocumented.is_empty(),
            "functions without a doc comment and a ```rhai example: {undocumented:#?}"
        );
        let mut engine = Engine::new_raw();
        register(&mut engine);
        let json = engine.gen_fn_metadata_to_json(false).unwrap();
        let meta: serde_json::Value = serde_json::from_str(&json).unwrap();
        let registered = meta["functions"].as_array().unwrap().len();
        let listed: usize = docs.iter().map(|d| d.signatures.len()).sum();
        assert_eq!(registered, listed);
        let reference = api_reference();
        for d in &docs {
            assert!(d.signatures.iter().all(|s| reference.contains(s.as_str())));
        }
        assert!(
            reference.contains("`frame(name: string) -> Pose`"),
            "{reference}"
        );
    }

    #[test]
    fn signatures_read_as_scripts_write_them() {
        let p = |n: &str, t: &str| (n.to_string(), t.to_string());
        assert_eq!(
            signature(
                "line_to",
                &[p("track", "Track"), p("value", ""), p("seconds", "")],
                "Track"
            ),
            "line_to(track: Track, value, seconds) -> Track"
        );
        assert_eq!(
            signature("get$x", &[p("v", "Vec3")], "float"),
            "Vec3.x -> float"
        );
        assert_eq!(
            signature("*", &[p("a", "Rot"), p("v", "Vec3")], "Vec3"),
            "Rot * Vec3 -> Vec3"
        );
        assert_eq!(
            signature("!", &[p("c", "Condition")], "Condition"),
            "!Condition -> Condition"
        );
        assert_eq!(script_type("Res<Vec3>"), "Vec3");
        assert_eq!(script_type("&mut Track"), "Track");
    }

    #[test]
    fn comments_split_into_text_and_examples() {
        let (doc, ex) =
            split_comment("/// One line.\n/// Two.\n/// ```rhai\n/// let a = 1;\n///   a\n/// ```");
        assert_eq!(doc, "One line. Two.");
        assert_eq!(ex, vec!["let a = 1;\n  a".to_string()]);
    }

    #[test]
    fn function_names_leave_out_properties_and_operators() {
        let names = function_names();
        assert!(names.iter().any(|n| n == "hold"));
        assert!(!names.iter().any(|n| n.contains('$') || n == "*"));
    }
}
