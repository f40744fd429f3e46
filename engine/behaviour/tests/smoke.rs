use crate::common::*;

#[test]
fn smoke_behaviours_compile() {
    for f in ["reach", "hold_under_push", "transition"] {
        let p = root().join("behaviours").join(format!("{f}.rhai"));
        match engine().compile_file(&p) {
            Ok(plan) => println!("{f}: {} stages {:?}", plan.stages().len(), plan.tasks().iter().map(|t| &t.name).collect::<Vec<_>>()),
            Err(e) => panic!("{e}"),
        }
    }
    for (n, t) in [
        ("syntax.rhai", "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1.0, tasks: [ee_pose(hold()] });\nb\n"),
        ("typo.rhai", "let b = behaviour(\"x\");\nb.stage(\"a\", #{\n    duraton: 2,\n    tasks: [ee_pose(hold())],\n});\nb\n"),
        ("frame.rhai", "let h = frame(\"door/handel\");\nlet b = behaviour(\"x\");\nb\n"),
        ("nan.rhai", "let b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1.0, tasks: [ee_pose(hold()).weight(0.0/0.0)] });\nb\n"),
        ("loop.rhai", "let x = 0;\nloop { x += 1; }\n"),
        ("missing.rhai", "import \"nope\" as n;\nlet b = behaviour(\"x\");\nb\n"),
        ("escape.rhai", "import \"../etc/passwd\" as n;\nlet b = behaviour(\"x\");\nb\n"),
        ("empty.rhai", "let b = behaviour(\"x\");\nb\n"),
        ("inlib.rhai", "import \"arm\" as arm;\nlet b = behaviour(\"x\");\nb.stage(\"a\", #{ duration: 1.0, tasks: [arm::hold_pose(-1.0)] });\nb\n"),
    ] {
        let (_, e) = compile_err(n, t);
        println!("{e}");
    }
}
