//! Hot reload: the watcher picks up edits (saved in place or by rename, in the behaviour or in an
//! imported library), rejects a broken edit with its position, and ignores saves that change nothing.
use crate::common::*;
use std::path::Path;
use std::sync::mpsc::Receiver;
use std::time::Duration;
use wbmpc_behaviour::*;

const WAIT: Duration = Duration::from_secs(10);

fn script(weight: f64) -> String {
    format!("import \"tools\" as tools;\nlet b = behaviour(\"w\");\nb.stage(\"a\", #{{ duration: 1, tasks: [tools::grip({weight:?})] }});\nb\n")
}

/// Save like an editor: write a temp file next to it, then rename over it.
fn save_by_rename(path: &Path, text: &str) {
    let tmp = path.with_extension("rhai.swp");
    std::fs::write(&tmp, text).unwrap();
    std::fs::rename(&tmp, path).unwrap();
}

fn next(rx: &Receiver<WatchEvent>) -> WatchEvent {
    rx.recv_timeout(WAIT)
        .expect("the watcher delivered nothing")
}

#[test]
fn the_watcher_picks_up_edits_and_rejects_broken_ones() {
    let dir = temp_dir("watch");
    let libs = temp_dir("watchlib");
    let lib = write(
        &libs,
        "tools.rhai",
        "fn grip(w) { ee_pose(hold()).weight(w) }\n",
    );
    let main = write(&dir, "main.rhai", &script(1.0));
    let engine = BehaviourEngine::new(ctx_with(vec![libs.clone(), root().join("stdlib")]));
    let plan = engine.compile_file(&main).unwrap();
    let (watcher, rx) = PlanWatcher::start(engine, &plan).unwrap();

    // an edit saved by rename
    save_by_rename(&main, &script(5.0));
    let p2 = next(&rx).unwrap_or_else(|e| panic!("{e}"));
    assert_ne!(p2.version(), plan.version());
    assert_eq!(p2.stages()[0].tasks[0].weight.value, 5.0);

    // a broken edit, saved in place: an error with its position, nothing else
    std::fs::write(&main, "let b = behaviour(\"w\");\nb.stage(\"a\", #{ duraton: 1, tasks: [ee_pose(hold())] });\nb\n").unwrap();
    let e = next(&rx).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "{}:2:17: unknown key 'duraton' in stage 'a' (did you mean 'duration'?)",
            main.display()
        )
    );

    // fixed again
    save_by_rename(&main, &script(7.0));
    let p3 = next(&rx).unwrap();
    assert_eq!(p3.stages()[0].tasks[0].weight.value, 7.0);

    // an edit to the imported library, in another folder
    save_by_rename(&lib, "fn grip(w) { ee_pose(hold()).weight(w + 1) }\n");
    let p4 = next(&rx).unwrap();
    assert_eq!(p4.stages()[0].tasks[0].weight.value, 8.0);
    assert_ne!(p4.version(), p3.version());

    // a save that changes nothing is not delivered; other files in the folder are ignored
    std::fs::write(&main, script(7.0)).unwrap();
    std::fs::write(dir.join("notes.txt"), "unrelated").unwrap();
    assert!(
        rx.recv_timeout(Duration::from_millis(700)).is_err(),
        "nothing new to deliver"
    );

    // an edit that imports a library that does not exist yet; then the library is created
    save_by_rename(
        &main,
        "import \"later\" as later;\nlet b = behaviour(\"w\");\nb.stage(\"a\", #{ duration: 1, tasks: [later::grip(2)] });\nb\n",
    );
    let e = next(&rx).unwrap_err();
    assert!(
        e.to_string().contains("cannot find library \"later\""),
        "{e}"
    );
    save_by_rename(
        &libs.join("later.rhai"),
        "fn grip(w) { ee_pose(hold()).weight(w) }\n",
    );
    let p5 = next(&rx).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(p5.stages()[0].tasks[0].weight.value, 2.0);
    drop(watcher);
    // the watcher thread ended with the watcher: the channel is closed
    assert!(rx.recv_timeout(Duration::from_secs(2)).is_err());
}
