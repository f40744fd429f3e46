//! Every example in the API reference (`wbmpc doc`) runs.
use crate::common::*;
use wbmpc_behaviour::*;

const PRELUDE: &str = r#"
let target = pose(vec3(1.0, 0.0, 0.8), rot_rpy(deg(180), 0, 0));
let pre = approach(target, 0.1);
let handle = frame("door/handle");
const HINGE = frame("door/hinge");
let t = ee_pose(hold());
let b = behaviour("doc");
"#;

/// The script that runs one example: a stage-map fragment (`end_when: ...`) goes into a stage of
/// its own after the prelude's, other code runs before a one-stage behaviour.
fn example_script(example: &str) -> String {
    let tasks = "tasks: [ee_pose(hold()), base_position(hold())]";
    let code = example.trim_end_matches(';');
    match code.split_once(": ") {
        Some((key, value)) if key.chars().all(|c| c.is_ascii_lowercase() || c == '_') => {
            let rest = match key {
                "end_when" => "timeout: 5.0",
                _ => "duration: 1",
            };
            format!(
                "{PRELUDE}\nb.stage(\"s\", #{{ duration: 1, {tasks} }});\nb.stage(\"t\", #{{ {key}: {value}, {rest}, {tasks} }});\nb\n"
            )
        }
        _ => format!(
            "{PRELUDE}\n{code};\nlet b = behaviour(\"doc\");\nb.stage(\"s\", #{{ duration: 1, {tasks} }});\nb\n"
        ),
    }
}

/// Every example of every function compiles, validates and passes `wbmpc check`'s dry run.
#[test]
fn every_api_example_checks() {
    let dir = temp_dir("doc");
    let docs = api_docs();
    let mut checked = 0;
    for d in &docs {
        assert!(
            !d.examples.is_empty(),
            "`{:?}` has no example",
            d.signatures
        );
        for example in &d.examples {
            let text = example_script(example);
            let p = write(&dir, "example.rhai", &text);
            if let Err(e) = check_file(&p, &ctx()) {
                panic!("example of `{:?}` fails: {e}\n{text}", d.signatures);
            }
            checked += 1;
        }
    }
    assert!(checked >= docs.len());
    let reference = api_reference();
    assert!(reference.contains("`frame(name: string) -> Pose`"));
    for d in &docs {
        for e in &d.examples {
            assert!(e.lines().all(|l| reference.contains(l)), "{e}");
        }
    }
}

#[test]
fn the_readme_examples_compile() {
    for readme in ["engine/behaviour/README.md", "stdlib/README.md"] {
        let text = std::fs::read_to_string(root().join(readme)).unwrap();
        let blocks: Vec<&str> = text
            .split("```rhai\n")
            .skip(1)
            .map(|b| b.split("```").next().unwrap())
            .collect();
        assert!(!blocks.is_empty(), "{readme} has no rhai example");
        for (i, code) in blocks.iter().enumerate() {
            let dir = temp_dir("readme");
            let p = write(&dir, "example.rhai", code);
            if let Err(e) = engine().compile_file(&p) {
                panic!("{readme} example {i} fails: {e}\n{code}");
            }
        }
    }
}
