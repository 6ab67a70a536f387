//! Atomic file replacement: a reader sees either the old file or the complete new one.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, bail};

/// Writes `dest` atomically: `f` writes into a temporary file `.<name>.semloc.tmp<random>`
/// in the same folder, which is flushed, fsynced and renamed over `dest`; then the folder
/// is fsynced so the rename survives a power cut. On any error (from `f` or from the
/// file system) the temporary file is removed and `dest` is untouched.
///
/// Memory-mapped readers of the old `dest` keep reading the old bytes: rename replaces the
/// directory entry, not the old file's contents.
pub fn write_atomically(dest: &Path, f: impl FnOnce(&mut BufWriter<File>) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let name =
        dest.file_name().with_context(|| format!("cannot write {}: the path does not name a file", dest.display()))?;
    if dest.is_dir() {
        bail!("cannot write {}: it is a directory", dest.display());
    }
    let dir = match dest.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        bail!("cannot write {}: the folder {} does not exist", dest.display(), dir.display());
    }
    let prefix = format!(".{}.semloc.tmp", name.to_string_lossy());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix);
    // tempfile creates 0600 files; the renamed file must get what any new file gets
    // (0666 less the umask, as `File::create`), or a runtime under another user cannot
    // read the map.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let temp = builder.tempfile_in(dir).with_context(|| {
        format!("cannot create a temporary file in {} (to write {})", dir.display(), dest.display())
    })?;
    // From here on, dropping `temp_path` (on any early return) deletes the temporary file.
    let (file, temp_path) = temp.into_parts();
    let mut writer = BufWriter::new(file);
    f(&mut writer).with_context(|| format!("while writing {}", dest.display()))?;
    writer.flush().with_context(|| format!("cannot write {}", temp_path.display()))?;
    let file = writer
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("cannot write {}", temp_path.display()))?;
    file.sync_all().with_context(|| format!("cannot sync {} to disk", temp_path.display()))?;
    drop(file);
    temp_path
        .persist(dest)
        .map_err(|e| e.error)
        .with_context(|| format!("cannot rename the temporary file over {}", dest.display()))?;
    sync_dir(dir).with_context(|| format!("cannot sync the folder {} to disk", dir.display()))?;
    Ok(())
}

#[cfg(unix)]
fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

#[cfg(not(unix))]
fn sync_dir(_dir: &Path) -> std::io::Result<()> {
    // Directories cannot be opened as files here; the rename is as durable as the OS makes it.
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_files(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".semloc.tmp"))
            .collect()
    }

    #[test]
    fn writes_and_replaces() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("map.semloc");
        write_atomically(&dest, |w| Ok(w.write_all(b"first")?)).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"first");
        write_atomically(&dest, |w| Ok(w.write_all(b"second, longer")?)).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"second, longer");
        assert!(temp_files(dir.path()).is_empty());
    }

    #[test]
    fn failure_midway_leaves_the_old_file_and_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("map.semloc");
        std::fs::write(&dest, b"old contents").unwrap();
        let mut seen_temp = Vec::new();
        let err = write_atomically(&dest, |w| {
            w.write_all(&[7u8; 100_000])?;
            w.flush()?;
            seen_temp = temp_files(dir.path());
            anyhow::bail!("simulated failure after 100 kB")
        })
        .unwrap_err();
        assert!(format!("{err:#}").contains("simulated failure"), "{err:#}");
        assert_eq!(seen_temp.len(), 1, "the data went to one temporary file");
        assert!(seen_temp[0].starts_with(".map.semloc.semloc.tmp"), "{}", seen_temp[0]);
        assert_eq!(std::fs::read(&dest).unwrap(), b"old contents");
        assert!(temp_files(dir.path()).is_empty(), "temporary file left behind");
    }

    #[test]
    fn unwritable_destinations_give_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("no/such/folder/map.semloc");
        let err = format!("{:#}", write_atomically(&missing, |_| Ok(())).unwrap_err());
        assert!(err.contains("does not exist"), "{err}");

        let err = format!("{:#}", write_atomically(dir.path(), |_| Ok(())).unwrap_err());
        assert!(err.contains("is a directory"), "{err}");

        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let locked = dir.path().join("locked");
            std::fs::create_dir(&locked).unwrap();
            std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o500)).unwrap();
            // Root ignores directory permissions; only check when they apply.
            if std::fs::write(locked.join("probe"), b"").is_err() {
                let err = format!("{:#}", write_atomically(&locked.join("map.semloc"), |_| Ok(())).unwrap_err());
                assert!(err.contains("cannot create a temporary file"), "{err}");
            }
            std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o700)).unwrap();
        }
    }
}
