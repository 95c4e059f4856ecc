//! `densebody fit` rejects bad meshes with exit code 3 and an error naming the file.

use std::process::Command;

fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_densebody"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_meshes_fail_with_exit_code_3() {
    let dir = std::env::temp_dir().join(format!("densebody_fit_cli_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("empty.obj", "", "not an OBJ"),
        ("nofaces.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
        (
            "nan.obj",
            "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n",
            "non-finite",
        ),
        (
            "index.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
            "outside",
        ),
        ("text.obj", "hello world\n", "not an OBJ"),
        ("garbage.obj", "v 1 x 2\n", "bad vertex"),
    ];
    for (name, text, msg) in cases {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let out = dir.join("out.json");
        let (code, err) = run(&["fit", p.to_str().unwrap(), "-o", out.to_str().unwrap()]);
        assert_eq!(code, 3, "{name}: {err}");
        assert!(err.contains(name) && err.contains(msg), "{name}: {err}");
        assert!(!out.exists());
    }
    let (code, err) = run(&[
        "fit",
        dir.join("missing.obj").to_str().unwrap(),
        "-o",
        "x.json",
    ]);
    assert_eq!(code, 3, "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
