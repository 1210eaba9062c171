//! Helpers for the workspace-level tests in `tests/tests/`.
//!
//! vcan tests are `#[ignore = "vcan: ..."]` so that a plain `cargo test` on a host
//! without CAN lists them as ignored (a visible notice) instead of passing. The
//! README's test command runs them through `tests/with-vcan`, which brings up vcan
//! (on the host, or in a VM with its own kernel) and sets `CAN_IFACES`.

pub mod rig;

/// The CAN interfaces the runner brought up, at least `n` of them.
///
/// Panics, naming the runner, when there are none: a vcan test must never pass
/// without a bus.
pub fn vcan_ifaces(n: usize) -> Vec<String> {
    let list = std::env::var("CAN_IFACES").unwrap_or_default();
    let ifaces: Vec<String> = list.split(',').filter(|s| !s.is_empty()).map(str::to_string).collect();
    assert!(
        ifaces.len() >= n,
        "this test needs {n} vcan interface(s) but CAN_IFACES={list:?}; run it through the runner: \
         tests/with-vcan --ifaces {n} -- cargo test -p system-tests -- --ignored"
    );
    for i in &ifaces[..n] {
        assert!(
            std::path::Path::new(&format!("/sys/class/net/{i}")).exists(),
            "CAN_IFACES names {i}, but no such interface exists here; run through tests/with-vcan"
        );
    }
    ifaces
}

/// Which runner brought the interfaces up (`host` or `vm`), for messages.
pub fn runner() -> String {
    std::env::var("VCAN_RUNNER").unwrap_or_else(|_| "none".into())
}

/// A binary of this workspace, in the profile folder of the running executable.
pub fn workspace_bin(name: &str) -> std::path::PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let mut dir = exe.parent().expect("target folder");
    if dir.ends_with("deps") {
        dir = dir.parent().expect("target profile folder");
    }
    let p = dir.join(name);
    assert!(p.exists(), "{} not built: run `cargo build --release --workspace` first", p.display());
    p
}

/// The repository's root folder.
pub fn repo_root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}
