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

#[test]
fn every_api_example_runs() {
    let dir = temp_dir("doc");
    let docs = api_docs();
    for d in &docs {
        assert!(
            !d.examples.is_empty(),
            "`{:?}` has no example",
            d.signatures
        );
        for example in &d.examples {
            // `key: value` examples are stage-map fragments: run the value
            let code = match example.split_once(": ") {
                Some((key, value)) if key.chars().all(|c| c.is_ascii_lowercase() || c == '_') => {
                    value.to_string()
                }
                _ => example.to_string(),
            };
            let code = code.trim_end_matches(';');
            let text = format!("{PRELUDE}\n{code};\nlet b = behaviour(\"doc\");\nb.stage(\"s\", #{{ duration: 1, tasks: [ee_pose(hold())] }});\nb\n");
            let p = write(&dir, "example.rhai", &text);
            if let Err(e) = engine().compile_file(&p) {
                panic!("example of `{:?}` fails: {e}\n{text}", d.signatures);
            }
        }
    }
    let reference = api_reference();
    assert!(reference.contains("`frame(name: string) -> Pose`"));
    for d in &docs {
        assert!(d
            .examples
            .iter()
            .all(|e| reference.contains(e.lines().next().unwrap_or(""))));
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
