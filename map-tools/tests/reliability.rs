//! `map-tools pack` under faults: SIGKILL at many points of a run over an existing map,
//! clean failures (missing label image, injected write failure, full disk, read-only
//! folder), a reader that keeps the old map mapped while it is replaced, and determinism
//! of the output. See docs/RELIABILITY.md.

mod common;

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::stderr;
use semloc::map::{ExampleMap, Map, SectionKind};

/// What the lund tests of this file read.
const LUND_FILES: &[&str] = &["sfm_db", "database.db"];

const BIN: &str = env!("CARGO_BIN_EXE_map-tools");

/// `pack` of the lund database model to `out`.
fn pack_command(lund: &Path, out: &Path) -> Command {
    let mut cmd = Command::new(BIN);
    cmd.arg("pack")
        .arg("--sfm")
        .arg(lund.join("sfm_db"))
        .arg("--database")
        .arg(lund.join("database.db"))
        .arg("-o")
        .arg(out);
    cmd
}

/// A valid map that differs from lund's: what the destination held before.
fn old_map() -> Vec<u8> {
    ExampleMap::new(77).to_bytes().unwrap().0
}

/// Temporary files `write_atomically` leaves in `dir` (`.<name>.semloc.tmp<random>`).
fn temp_files(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".semloc.tmp"))
        .collect()
}

fn assert_failed_cleanly(o: &Output, expect: &str) {
    let err = stderr(o);
    assert!(!o.status.success(), "pack should have failed: {err}");
    assert!(err.contains(expect), "the error should mention {expect:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn sigkill_at_any_point_of_pack_leaves_the_previous_map_intact() {
    use std::os::unix::process::ExitStatusExt;
    let Some(lund) = common::lund(LUND_FILES) else { return };
    let dir = tempfile::tempdir().unwrap();
    let dest = dir.path().join("map.semloc");
    let old = old_map();
    let reference = dir.path().join("reference.semloc");
    let o = pack_command(&lund, &reference).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let new = std::fs::read(&reference).unwrap();
    std::fs::remove_file(&reference).unwrap();

    // What the destination may hold after any kill: the old map, or (when pack finished
    // first) the complete new one. Never anything else.
    let check = |what: &str| {
        let now = std::fs::read(&dest).unwrap();
        assert!(now == old || now == new, "{what}: the destination is neither the old nor the new map");
        if now == new {
            Map::from_bytes(&now[..]).unwrap().verify().unwrap();
        }
        now == old
    };

    // 1. Fixed delays across the run (it takes ~0.1 s: start-up, reading, compiling, writing).
    let mut killed_with_old_intact = 0;
    for delay_ms in [0, 2, 5, 10, 20, 35, 50, 75, 100, 150] {
        std::fs::write(&dest, &old).unwrap();
        let mut child = pack_command(&lund, &dest).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill(); // SIGKILL; a no-op error when it has already exited
        let status = child.wait().unwrap();
        let old_intact = check(&format!("SIGKILL after {delay_ms} ms"));
        // A kill that lands after the rename (while the folder is synced or the summary
        // printed) finds the new map in place: also correct.
        if status.signal() == Some(9) && old_intact {
            killed_with_old_intact += 1;
        }
        for t in temp_files(dir.path()) {
            std::fs::remove_file(dir.path().join(t)).unwrap();
        }
    }
    assert!(killed_with_old_intact > 0, "no run was killed before it replaced the map");

    // 2. Kill inside the write: poll the folder and SIGKILL the moment the temporary file
    //    appears (it lives from creation through writing and fsync to the rename). A
    //    temporary file still there after the kill proves the kill landed mid-write.
    let mut mid_write = 0;
    for attempt in 0..40 {
        std::fs::write(&dest, &old).unwrap();
        let mut child = pack_command(&lund, &dest).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
        let deadline = Instant::now() + Duration::from_secs(60);
        while temp_files(dir.path()).is_empty() && child.try_wait().unwrap().is_none() && Instant::now() < deadline {}
        let _ = child.kill();
        let status = child.wait().unwrap();
        let old_intact = check(&format!("SIGKILL at the temporary file, attempt {attempt}"));
        let left = temp_files(dir.path());
        if status.signal() == Some(9) && !left.is_empty() {
            assert!(old_intact, "killed mid-write, yet the destination changed");
            // A hard kill cannot clean up: the partial temporary file stays (hidden, named
            // after the destination, never read by the runtime).
            assert_eq!(left.len(), 1);
            assert!(left[0].starts_with(".map.semloc.semloc.tmp"), "{left:?}");
            mid_write += 1;
        }
        for t in left {
            std::fs::remove_file(dir.path().join(t)).unwrap();
        }
        if mid_write >= 3 {
            break;
        }
    }
    eprintln!("{killed_with_old_intact} of 10 delayed kills before the rename, {mid_write} kills mid-write");
    assert!(mid_write > 0, "never managed to kill pack while it was writing");

    // After a kill, the next pack succeeds and replaces the old map.
    std::fs::write(&dest, &old).unwrap();
    let o = pack_command(&lund, &dest).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(&dest).unwrap(), new);
    assert!(temp_files(dir.path()).is_empty());
}

#[test]
fn a_reader_keeps_the_old_map_while_pack_replaces_it() {
    let Some(lund) = common::lund(LUND_FILES) else { return };
    let dir = tempfile::tempdir().unwrap();
    let dest = dir.path().join("map.semloc");
    let old = old_map();
    std::fs::write(&dest, &old).unwrap();
    let mapped = Map::open_verified(&dest).unwrap();
    let o = pack_command(&lund, &dest).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    // The rename replaced the directory entry, not the mapped file's bytes.
    assert_eq!(mapped.as_bytes(), &old[..]);
    mapped.verify().unwrap();
    assert_eq!(Map::open_verified(&dest).unwrap().images().len(), 24);
}

#[test]
fn a_missing_label_image_fails_cleanly_and_keeps_the_old_map() {
    let Some(lund) = common::lund(LUND_FILES) else { return };
    let dir = tempfile::tempdir().unwrap();
    let dest = dir.path().join("map.semloc");
    let old = old_map();
    std::fs::write(&dest, &old).unwrap();
    let labels = dir.path().join("labels");
    std::fs::create_dir(&labels).unwrap();
    let o = pack_command(&lund, &dest).arg("--labels").arg(&labels).output().unwrap();
    assert_failed_cleanly(&o, "label image");
    assert_eq!(std::fs::read(&dest).unwrap(), old);
    assert!(temp_files(dir.path()).is_empty());
}

/// A write failure in the middle of the map, injected without any hook in the code:
/// the file-size limit (`ulimit -f`, RLIMIT_FSIZE) makes writes past 64 KiB fail with
/// EFBIG ("File too large"); SIGXFSZ is ignored so the write returns the error instead
/// of killing the process. The limit is inherited by `map-tools` through `exec`.
#[test]
fn a_write_failure_midway_keeps_the_old_map_and_removes_the_temporary_file() {
    let Some(lund) = common::lund(LUND_FILES) else { return };
    let dir = tempfile::tempdir().unwrap();
    let dest = dir.path().join("map.semloc");
    let old = old_map();
    std::fs::write(&dest, &old).unwrap();
    let mut cmd = Command::new("bash");
    cmd.args(["-c", "trap '' XFSZ; ulimit -f 64; exec \"$@\"", "bash", BIN]);
    let pack = pack_command(&lund, &dest);
    cmd.args(pack.get_args());
    let o = cmd.output().unwrap();
    assert_failed_cleanly(&o, "File too large");
    assert!(stderr(&o).contains("map.semloc"), "the error names the destination: {}", stderr(&o));
    assert_eq!(std::fs::read(&dest).unwrap(), old);
    assert!(temp_files(dir.path()).is_empty(), "temporary file left: {:?}", temp_files(dir.path()));
}

/// A small tmpfs, unmounted on drop. `None` when mounting is not permitted (not root, or
/// a container without CAP_SYS_ADMIN).
struct TinyFs {
    dir: tempfile::TempDir,
}

impl TinyFs {
    fn mount(size: &str) -> Option<Self> {
        let dir = tempfile::tempdir().ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            Some(Self { dir })
        } else {
            eprintln!("skipping: cannot mount a tmpfs here (needs root / CAP_SYS_ADMIN)");
            None
        }
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    fn remount_read_only(&self) -> bool {
        Command::new("mount").args(["-o", "remount,ro"]).arg(self.path()).status().is_ok_and(|s| s.success())
    }
}

impl Drop for TinyFs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.dir.path()).status();
    }
}

#[test]
fn a_full_disk_or_read_only_folder_fails_cleanly_and_keeps_the_old_map() {
    let Some(lund) = common::lund(LUND_FILES) else { return };
    // 256 KiB: room for the old map (~5 KB), not for lund's (~1.1 MB).
    let Some(fs) = TinyFs::mount("256k") else {
        return;
    };
    let dest = fs.path().join("map.semloc");
    let old = old_map();
    std::fs::write(&dest, &old).unwrap();

    let o = pack_command(&lund, &dest).output().unwrap();
    assert_failed_cleanly(&o, "No space left on device");
    assert_eq!(std::fs::read(&dest).unwrap(), old);
    assert!(temp_files(fs.path()).is_empty(), "temporary file left: {:?}", temp_files(fs.path()));

    assert!(fs.remount_read_only(), "remount read-only");
    let o = pack_command(&lund, &dest).output().unwrap();
    assert_failed_cleanly(&o, "Read-only file system");
    assert!(stderr(&o).contains("cannot create a temporary file"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&dest).unwrap(), old);
}

/// Regression test for a bug found here: `write_atomically` created its temporary file
/// through `tempfile`, whose files are mode 0600, and renamed it over the destination, so
/// every packed map was readable by its owner only (and replacing a 0644 map made it
/// 0600): a runtime under another user could not open it. It must get the permissions
/// any newly created file gets (0666 less the umask), like `File::create`.
#[cfg(unix)]
#[test]
fn atomic_write_gives_ordinary_file_permissions_not_0600() {
    use std::io::Write;
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let probe = dir.path().join("probe");
    std::fs::File::create(&probe).unwrap();
    let expected = std::fs::metadata(&probe).unwrap().permissions().mode() & 0o777;
    let dest = dir.path().join("map.semloc");
    map_tools::atomic::write_atomically(&dest, |w| Ok(w.write_all(b"map")?)).unwrap();
    let got = std::fs::metadata(&dest).unwrap().permissions().mode() & 0o777;
    assert_eq!(got, expected, "mode {got:o}, a newly created file gets {expected:o}");
}

/// Splits a map into its sections' bytes by kind.
fn sections(bytes: &[u8]) -> Vec<(SectionKind, Vec<u8>)> {
    let map = Map::from_bytes(bytes).unwrap();
    map.verify().unwrap();
    map.section_report().iter().map(|s| (s.kind, map.section_bytes(s.kind).unwrap().to_vec())).collect()
}

#[test]
fn pack_is_deterministic_and_only_provenance_depends_on_the_input_paths() {
    let Some(lund) = common::lund(LUND_FILES) else { return };
    let dir = tempfile::tempdir().unwrap();
    let run = |cmd: &mut Command| {
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    };

    // Same absolute inputs, two output folders, one and two rayon threads.
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    run(pack_command(&lund, &a.join("map.semloc")).env("RAYON_NUM_THREADS", "1"));
    run(pack_command(&lund, &b.join("map.semloc")).env("RAYON_NUM_THREADS", "2"));
    let map_a = std::fs::read(a.join("map.semloc")).unwrap();
    assert_eq!(map_a, std::fs::read(b.join("map.semloc")).unwrap(), "same inputs, different bytes");

    // The same data under two different folders, given as relative paths from each folder:
    // identical bytes. Given as absolute paths: only PROVENANCE differs (it records them).
    let mut relative = Vec::new();
    let mut absolute = Vec::new();
    for name in ["x", "y"] {
        let root = dir.path().join(name);
        std::fs::create_dir_all(&root).unwrap();
        std::os::unix::fs::symlink(lund.join("sfm_db"), root.join("sfm")).unwrap();
        std::os::unix::fs::symlink(lund.join("database.db"), root.join("database.db")).unwrap();
        let mut cmd = Command::new(BIN);
        cmd.current_dir(&root).args(["pack", "--sfm", "sfm", "--database", "database.db", "-o", "map.semloc"]);
        run(&mut cmd);
        relative.push(std::fs::read(root.join("map.semloc")).unwrap());
        let mut cmd = Command::new(BIN);
        cmd.arg("pack").arg("--sfm").arg(root.join("sfm")).arg("--database").arg(root.join("database.db"));
        run(cmd.arg("-o").arg(root.join("abs.semloc")));
        absolute.push(std::fs::read(root.join("abs.semloc")).unwrap());
    }
    assert_eq!(relative[0], relative[1], "relative inputs from two folders give different bytes");
    assert_ne!(absolute[0], absolute[1], "provenance is expected to record the input paths");
    let (sx, sy) = (sections(&absolute[0]), sections(&absolute[1]));
    assert_eq!(sx.len(), sy.len());
    for ((kind, x), (_, y)) in sx.iter().zip(&sy) {
        if *kind == SectionKind::PROVENANCE {
            assert_ne!(x, y);
        } else {
            assert_eq!(x, y, "section {kind} depends on the input paths");
        }
    }
    // And every non-provenance section equals the first run's.
    for ((kind, x), (_, y)) in sx.iter().zip(&sections(&map_a)) {
        if *kind != SectionKind::PROVENANCE {
            assert_eq!(x, y, "section {kind} differs between runs");
        }
    }
}
