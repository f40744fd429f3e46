//! Library sharing: search path, folder libraries with manifests, cycles, errors inside libraries,
//! content hashes over imports, and no stale modules between compiles.
use crate::common::*;
use wbmpc_behaviour::*;

const USES_DOOR_TOOLS: &str = "import \"door_tools\" as door;\nlet b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [door::grip(3.0)] });\nb\n";

#[test]
fn a_folder_library_with_a_compatible_manifest_is_used() {
    let dir = temp_dir("folderlib");
    write(
        &dir,
        "door_tools/library.toml",
        "name = \"door_tools\"\nversion = \"0.2.0\"\napi = 1\n",
    );
    write(
        &dir,
        "door_tools/lib.rhai",
        "import \"arm\" as arm;\nfn grip(w) { arm::hold_pose(w) }\n",
    );
    let p = write(&dir, "main.rhai", USES_DOOR_TOOLS);
    let plan = engine().compile_file(&p).unwrap();
    assert_eq!(plan.stages()[0].tasks[0].weight.value, 3.0);
    let names: Vec<String> = plan
        .files()
        .iter()
        .map(|f| f.strip_prefix(&dir).unwrap_or(f).display().to_string())
        .collect();
    assert_eq!(
        names[..3],
        [
            "main.rhai".to_string(),
            "door_tools/lib.rhai".into(),
            "door_tools/library.toml".into()
        ]
    );
    assert!(
        plan.files().iter().any(|f| f.ends_with("stdlib/arm.rhai")),
        "nested imports are part of the plan"
    );
}

#[test]
fn an_incompatible_library_is_refused_clearly() {
    let dir = temp_dir("badapi");
    let manifest = write(
        &dir,
        "door_tools/library.toml",
        "name = \"door_tools\"\nversion = \"3.0.0\"\napi = 2\n",
    );
    write(
        &dir,
        "door_tools/lib.rhai",
        "fn grip(w) { ee_pose(hold()).weight(w) }\n",
    );
    let p = write(&dir, "main.rhai", USES_DOOR_TOOLS);
    let e = engine().compile_file(&p).unwrap_err();
    assert_eq!(e.kind, ScriptErrorKind::Import);
    assert_eq!(
        e.to_string(),
        format!("{}:1:1: library 'door_tools' 3.0.0 ({}) needs behaviour API 2; this wbmpc provides API 1", p.display(), manifest.display())
    );
    // a manifest with a typo is refused too
    std::fs::write(
        &manifest,
        "name = \"door_tools\"\nversoin = \"3.0.0\"\napi = 1\n",
    )
    .unwrap();
    let e = engine().compile_file(&p).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!(
            "{}:1:1: bad library manifest {}: unknown field `versoin`",
            p.display(),
            manifest.display()
        )),
        "{e}"
    );
}

#[test]
fn import_cycles_are_reported() {
    let dir = temp_dir("cycle");
    write(&dir, "a.rhai", "import \"b\" as b;\nfn fa() { 1 }\n");
    write(&dir, "b.rhai", "import \"a\" as a;\nfn fb() { 2 }\n");
    let p = write(
        &dir,
        "main.rhai",
        "import \"a\" as a;\nlet b = behaviour(\"x\");\nb\n",
    );
    let e = engine().compile_file(&p).unwrap_err();
    assert_eq!(e.kind, ScriptErrorKind::Import);
    assert!(e.message.starts_with("import cycle: "), "{e}");
    assert!(
        e.message.contains("a -> b -> a") || e.message.contains("b -> a -> b"),
        "{e}"
    );
}

#[test]
fn a_syntax_error_inside_a_library_points_into_the_library() {
    let dir = temp_dir("libsyntax");
    let lib = write(
        &dir,
        "door_tools.rhai",
        "fn grip(w) {\n    ee_pose(hold()).weight(w\n}\n",
    );
    let p = write(&dir, "main.rhai", USES_DOOR_TOOLS);
    let e = engine().compile_file(&p).unwrap_err();
    assert_eq!(e.kind, ScriptErrorKind::Syntax);
    assert_eq!(
        e.to_string(),
        format!(
            "{}:3:1: Expecting ',' to separate the arguments to function call 'weight'",
            lib.display()
        )
    );
}

#[test]
fn the_plan_version_covers_imports_and_a_library_edit_is_never_stale() {
    let dir = temp_dir("version");
    let lib = write(
        &dir,
        "door_tools.rhai",
        "fn grip(w) { ee_pose(hold()).weight(w) }\n",
    );
    let p = write(&dir, "main.rhai", USES_DOOR_TOOLS);
    let engine = engine();
    let v1 = engine.compile_file(&p).unwrap();
    let again = engine.compile_file(&p).unwrap();
    assert_eq!(v1.version(), again.version(), "same sources, same hash");
    assert_eq!(v1.version_hex().len(), 16);
    // edit only the library: the same engine compiles the new code, and the hash changes
    std::fs::write(&lib, "fn grip(w) { ee_pose(hold()).weight(w * 2) }\n").unwrap();
    let v2 = engine.compile_file(&p).unwrap();
    assert_ne!(v1.version(), v2.version());
    assert_eq!(v2.stages()[0].tasks[0].weight.value, 6.0);
}

#[test]
fn the_search_path_order_and_the_environment_variable() {
    let first = temp_dir("first");
    let second = temp_dir("second");
    write(
        &first,
        "door_tools.rhai",
        "fn grip(w) { ee_pose(hold()).weight(1) }\n",
    );
    write(
        &second,
        "door_tools.rhai",
        "fn grip(w) { ee_pose(hold()).weight(2) }\n",
    );
    let dir = temp_dir("main");
    let p = write(&dir, "main.rhai", USES_DOOR_TOOLS);
    let plan = BehaviourEngine::new(ctx_with(vec![first.clone(), second.clone()]))
        .compile_file(&p)
        .unwrap();
    assert_eq!(
        plan.stages()[0].tasks[0].weight.value,
        1.0,
        "the first folder on the path wins"
    );
    // the behaviour's own folder comes before the path
    write(
        &dir,
        "door_tools.rhai",
        "fn grip(w) { ee_pose(hold()).weight(9) }\n",
    );
    let plan = BehaviourEngine::new(ctx_with(vec![first.clone(), second.clone()]))
        .compile_file(&p)
        .unwrap();
    assert_eq!(plan.stages()[0].tasks[0].weight.value, 9.0);
    // WBMPC_BEHAVIOUR_PATH, then the stdlib (the only test that touches this variable)
    let joined = std::env::join_paths([second.clone(), first.clone()]).unwrap();
    unsafe { std::env::set_var("WBMPC_BEHAVIOUR_PATH", &joined) };
    let path = ScriptContext::default_search_path(Some(root().join("stdlib")));
    unsafe { std::env::remove_var("WBMPC_BEHAVIOUR_PATH") };
    assert_eq!(path, vec![second, first, root().join("stdlib")]);
}

#[test]
fn an_error_raised_in_a_library_function_names_the_call_site() {
    let dir = temp_dir("libcall");
    let p = write(&dir, "main.rhai", "import \"arm\" as arm;\nlet b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1, tasks: [arm::hold_pose(-1.0)] });\nb\n");
    let e = engine().compile_file(&p).unwrap_err();
    // the line of hold_pose's body in the stdlib
    let arm = std::fs::read_to_string(root().join("stdlib/arm.rhai")).unwrap();
    let line = 2 + arm
        .lines()
        .position(|l| l.starts_with("fn hold_pose("))
        .expect("hold_pose in stdlib/arm.rhai");
    assert_eq!(
        e.to_string(),
        format!(
            "{}:{line}:21: weight of task 'ee_pose' is -1: it must be finite and >= 0 (in 'hold_pose' called at {}:3:43)",
            root().join("stdlib/arm.rhai").display(),
            p.display()
        )
    );
}
