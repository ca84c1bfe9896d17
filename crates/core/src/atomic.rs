//! Writing outputs so that nothing a user relies on is clobbered or left half-written.
//!
//! A regular file (or a missing path) is written through a hidden temporary beside it, synced
//! and renamed over it: readers see the old file or the whole new one. A symlink is followed
//! and its target replaced the same way, so the link stays a link. Anything else that stands at
//! the path — a FIFO another process reads, `/dev/null`, `/dev/stdout`, a socket — is written
//! through, never replaced. Every Beckon output goes through here.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Where a write to a path goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OutputTarget {
    /// A regular file or nothing: replaced atomically (this path, symlinks resolved).
    Replace(PathBuf),
    /// A FIFO, device or socket: opened and written in place.
    WriteThrough(PathBuf),
}

impl OutputTarget {
    /// The path that is written.
    pub fn path(&self) -> &Path {
        match self {
            OutputTarget::Replace(p) | OutputTarget::WriteThrough(p) => p,
        }
    }
}

/// Symlinks followed before giving up (as the kernel's own limit).
const MAX_LINKS: usize = 40;

/// What a write to `path` will do: symlinks are followed (a dangling one to where it points); a
/// folder is an error.
pub fn resolve_output(path: &Path) -> std::io::Result<OutputTarget> {
    let mut p = path.to_owned();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&p) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(OutputTarget::Replace(p)),
            Err(e) => return Err(e),
            Ok(m) if m.file_type().is_symlink() => {
                let target = std::fs::read_link(&p)?;
                p = match p.parent() {
                    Some(dir) if target.is_relative() => dir.join(target),
                    _ => target,
                };
            }
            Ok(m) if m.is_file() => return Ok(OutputTarget::Replace(p)),
            Ok(m) if m.is_dir() => return Err(std::io::Error::new(std::io::ErrorKind::IsADirectory, "is a folder")),
            Ok(_) => return Ok(OutputTarget::WriteThrough(p)),
        }
    }
    Err(std::io::Error::other("too many levels of symbolic links"))
}

/// The temporary a write to `path` goes through: `.NAME.PID.tmp` in the same folder (a rename
/// is atomic only within one file system); for a name too long to take the additions (file
/// names stop at 255 bytes), `.HASH.PID.tmp` with a hash of the name.
pub fn temporary_for(path: &Path) -> Option<PathBuf> {
    Some(path.with_file_name(format!("{}{}.tmp", temporary_prefix(path)?, std::process::id())))
}

/// `.NAME.` or `.HASH.`: what every temporary of a write to `path` starts with.
fn temporary_prefix(path: &Path) -> Option<String> {
    let name = path.file_name()?.to_string_lossy().into_owned();
    // 255 bytes less ".", ".", a PID of up to 10 digits and ".tmp".
    if name.len() <= 255 - 16 {
        return Some(format!(".{name}."));
    }
    // FNV-1a: stable across runs, so the next run finds a killed run's temporary.
    let hash = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    Some(format!(".{hash:016x}."))
}

/// Removes temporaries of writes to `path` left by Beckon processes that no longer run (killed
/// before they could rename or remove them). Best effort: what cannot be removed stays.
pub fn remove_stale_temporaries(path: &Path) {
    let (Some(dir), Some(prefix)) = (path.parent(), temporary_prefix(path)) else { return };
    let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some(pid) = file.to_str().and_then(|f| f.strip_prefix(&prefix)).and_then(|rest| rest.strip_suffix(".tmp")) else { continue };
        let Ok(pid) = pid.parse::<u32>() else { continue };
        if pid != std::process::id() && !process_runs(pid) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Whether process `pid` runs (Linux: it has a `/proc` entry; elsewhere assumed to).
fn process_runs(pid: u32) -> bool {
    let proc = Path::new("/proc");
    !proc.is_dir() || proc.join(pid.to_string()).exists()
}

/// Temporaries being written, and folders made for outputs, that [`remove_in_progress`] removes
/// when the process must end at once (a second Ctrl-C): nothing half-written stays under any
/// name.
static IN_PROGRESS: std::sync::Mutex<Vec<(PathBuf, bool)>> = std::sync::Mutex::new(Vec::new());

fn in_progress() -> std::sync::MutexGuard<'static, Vec<(PathBuf, bool)>> {
    IN_PROGRESS.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Notes the temporary `path` as being written (until [`done_with`]).
pub fn writing(path: &Path) {
    in_progress().push((path.to_owned(), false));
}

/// Notes the folder `dir` as made for an output being written: removed with the temporaries if
/// it is empty then (until [`done_with`]).
pub fn made_folder(dir: &Path) {
    in_progress().push((dir.to_owned(), true));
}

/// `path` is committed or removed: no longer in progress.
pub fn done_with(path: &Path) {
    in_progress().retain(|(p, _)| p != path);
}

/// Removes every temporary still being written and then every folder made for them that is
/// empty; returns how many files it removed. For a process about to end at once.
pub fn remove_in_progress() -> usize {
    let all = std::mem::take(&mut *in_progress());
    let removed = all.iter().filter(|(p, dir)| !dir && std::fs::remove_file(p).is_ok()).count();
    for (p, _) in all.iter().filter(|(_, dir)| *dir).rev() {
        let _ = std::fs::remove_dir(p);
    }
    removed
}

/// An output being written: to a temporary that [`OutputFile::commit`] renames into place, or
/// straight through to a FIFO or device. Dropped uncommitted, the temporary is removed.
#[derive(Debug)]
pub struct OutputFile {
    target: OutputTarget,
    tmp: Option<PathBuf>,
    w: Option<std::io::BufWriter<std::fs::File>>,
}

impl OutputFile {
    /// Opens a write to `path` (see the module's rules), removing stale temporaries first.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let target = resolve_output(path)?;
        let (tmp, file) = match &target {
            OutputTarget::Replace(p) => {
                remove_stale_temporaries(p);
                let tmp = temporary_for(p).ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file path"))?;
                let f = std::fs::File::create(&tmp)?;
                writing(&tmp);
                (Some(tmp), f)
            }
            // No truncation and no creation: what stands there keeps its kind and permissions.
            OutputTarget::WriteThrough(p) => (None, std::fs::OpenOptions::new().write(true).open(p)?),
        };
        Ok(Self { target, tmp, w: Some(std::io::BufWriter::new(file)) })
    }

    /// Where the output goes.
    pub fn target(&self) -> &OutputTarget {
        &self.target
    }

    /// Flushes what was written so far to the file (a FIFO's reader sees it now).
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.writer()?.flush()
    }

    fn writer(&mut self) -> std::io::Result<&mut std::io::BufWriter<std::fs::File>> {
        self.w.as_mut().ok_or_else(|| std::io::Error::other("already committed"))
    }

    /// Flushes, syncs and renames the temporary into place (a write-through target is only
    /// flushed: a device may not sync). A second call does nothing.
    pub fn commit(&mut self) -> std::io::Result<()> {
        let Some(w) = self.w.take() else { return Ok(()) };
        let file = w.into_inner().map_err(|e| e.into_error())?;
        if let (Some(tmp), OutputTarget::Replace(path)) = (self.tmp.take(), &self.target) {
            let done = file.sync_all().and_then(|()| rename_durably(&tmp, path));
            if done.is_err() {
                let _ = std::fs::remove_file(&tmp);
            }
            done_with(&tmp);
            return done;
        }
        Ok(())
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.writer()?.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        OutputFile::flush(self)
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        if let Some(tmp) = self.tmp.take() {
            let _ = std::fs::remove_file(&tmp);
            done_with(&tmp);
        }
    }
}

/// Renames `from` to `to` and syncs the folder that holds `to`, so that the rename itself
/// survives a power cut (syncing the file alone does not make its new name durable: a save
/// answered just before the cut could come back as the old file). A file system that cannot
/// sync a folder is not an error.
pub fn rename_durably(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::rename(from, to)?;
    sync_folder_of(to)
}

/// Syncs the folder that holds `path` (see [`rename_durably`]).
pub fn sync_folder_of(path: &Path) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match std::fs::File::open(dir).and_then(|d| d.sync_all()) {
        Err(e) if matches!(e.kind(), std::io::ErrorKind::InvalidInput | std::io::ErrorKind::Unsupported) => Ok(()),
        other => other,
    }
}

/// Writes `path` with what `fill` writes, by the module's rules; on any error a temporary is
/// removed and a replaced file is left as it was.
pub fn write_atomic(path: &Path, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> std::io::Result<()> {
    let mut out = OutputFile::create(path)?;
    fill(&mut out)?;
    out.commit()
}

/// Moves a finished file `staged` to `dest` by the module's rules: renamed over a regular file
/// (a symlink's target), copied into a FIFO or device, copied atomically across file systems.
pub fn commit_file(staged: &Path, dest: &Path) -> std::io::Result<()> {
    let copy = |w: &mut dyn Write| std::io::copy(&mut std::fs::File::open(staged)?, w).map(|_| ());
    match resolve_output(dest)? {
        OutputTarget::Replace(p) => {
            if rename_durably(staged, &p).is_err() {
                write_atomic(&p, copy)?;
                std::fs::remove_file(staged)?;
            }
            Ok(())
        }
        OutputTarget::WriteThrough(p) => {
            write_atomic(&p, copy)?;
            std::fs::remove_file(staged)
        }
    }
}

/// Writes several files as one: `fill` writes them into a hidden staging folder inside `dir`,
/// and only when all of it succeeded is each moved to its name in `dir`. A failure part-way (a
/// full disk) leaves nothing under a final name, and no staging folder.
pub fn write_staged<E: From<std::io::Error>>(dir: &Path, fill: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), E> {
    std::fs::create_dir_all(dir)?;
    let staging = dir.join(format!(".staging.{}.tmp", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir(&staging)?;
    let result = fill(&staging).and_then(|()| {
        let mut names: Vec<_> = std::fs::read_dir(&staging)?.map(|e| e.map(|e| e.file_name())).collect::<Result<_, _>>()?;
        names.sort();
        for name in names {
            commit_file(&staging.join(&name), &dir.join(&name))?;
        }
        Ok(())
    });
    let _ = std::fs::remove_dir_all(&staging);
    result
}

/// Refuses outputs that would destroy each other or an input of the same command: two outputs
/// resolving to the same file, or an output that is an input. `outputs` and `inputs` are
/// `(flag, path)`; the error names both flags.
pub fn check_outputs(outputs: &[(&str, &Path)], inputs: &[(&str, &Path)]) -> Result<(), String> {
    // Canonical where the file exists, else its resolved target: two spellings of one file meet.
    let key = |p: &Path| -> Option<PathBuf> {
        let resolved = resolve_output(p).ok()?;
        if let OutputTarget::WriteThrough(_) = resolved {
            return None; // two outputs to /dev/null are fine
        }
        let r = resolved.path();
        std::fs::canonicalize(r).ok().or_else(|| {
            let dir = r.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
            Some(std::fs::canonicalize(dir).ok()?.join(r.file_name()?))
        })
    };
    let outs: Vec<(&str, &Path, Option<PathBuf>)> = outputs.iter().map(|&(f, p)| (f, p, key(p))).collect();
    for (i, (fa, pa, ka)) in outs.iter().enumerate() {
        let Some(ka) = ka else { continue };
        if let Some((fb, _, _)) = outs[..i].iter().find(|(_, _, kb)| kb.as_ref() == Some(ka)) {
            return Err(format!("{fb} and {fa} are the same file ({}): one would overwrite the other", pa.display()));
        }
        for &(fi, pi) in inputs {
            if std::fs::canonicalize(pi).ok().as_ref() == Some(ka) {
                return Err(format!("{fa} {} is the input {fi}: it would be overwritten", pa.display()));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("beckon-atomic-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = scratch("fail");
        let path = dir.join("out.txt");
        write_atomic(&path, |w| w.write_all(b"old")).unwrap();
        let e = write_atomic(&path, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(e.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "temporary removed");
        write_atomic(&path, |w| w.write_all(b"new")).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert!(write_atomic(Path::new("/"), |_| Ok(())).is_err());
        assert!(write_atomic(&dir, |_| Ok(())).is_err(), "a folder is not replaced");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn symlinks_stay_links_and_special_files_are_written_through() {
        let dir = scratch("links");
        let target = dir.join("real.txt");
        std::fs::write(&target, b"old").unwrap();
        let link = dir.join("link.txt");
        std::os::unix::fs::symlink("real.txt", &link).unwrap();
        write_atomic(&link, |w| w.write_all(b"new")).unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link is still a link");
        assert_eq!(std::fs::read(&target).unwrap(), b"new", "its target was replaced");
        // A dangling link: the file appears where it points.
        let dangling = dir.join("dangling.txt");
        std::os::unix::fs::symlink(dir.join("later.txt"), &dangling).unwrap();
        write_atomic(&dangling, |w| w.write_all(b"x")).unwrap();
        assert_eq!(std::fs::read(dir.join("later.txt")).unwrap(), b"x");
        // /dev/null stays a character device.
        assert_eq!(resolve_output(Path::new("/dev/null")).unwrap(), OutputTarget::WriteThrough("/dev/null".into()));
        write_atomic(Path::new("/dev/null"), |w| w.write_all(b"gone")).unwrap();
        assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
        // A loop of links is an error, not a hang.
        std::os::unix::fs::symlink("b", dir.join("a")).unwrap();
        std::os::unix::fs::symlink("a", dir.join("b")).unwrap();
        assert!(write_atomic(&dir.join("a"), |_| Ok(())).is_err());
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed_and_others_kept() {
        let dir = scratch("stale");
        let path = dir.join("events.jsonl");
        // PID 4194304 is above Linux's maximum: never a running process.
        let dead = dir.join(".events.jsonl.4194304.tmp");
        let mine = temporary_for(&path).unwrap();
        let other = dir.join(".other.jsonl.4194304.tmp");
        for p in [&dead, &mine, &other] {
            std::fs::write(p, b"").unwrap();
        }
        remove_stale_temporaries(&path);
        assert!(!dead.exists() && mine.exists() && other.exists());
        // A name of 250 bytes still gets a temporary within the 255-byte limit, and writes.
        let long = dir.join("x".repeat(250));
        let tmp = temporary_for(&long).unwrap();
        assert!(tmp.file_name().unwrap().len() <= 255 && tmp.parent() == long.parent());
        write_atomic(&long, |w| w.write_all(b"ok")).unwrap();
        assert_eq!(std::fs::read(&long).unwrap(), b"ok");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn outputs_that_collide_or_hit_an_input_are_refused() {
        let dir = scratch("collide");
        let input = dir.join("in.npz");
        std::fs::write(&input, b"data").unwrap();
        let a = dir.join("a.jsonl");
        let e = check_outputs(&[("--events", &a), ("--frames", &dir.join(".").join("a.jsonl"))], &[]).unwrap_err();
        assert!(e.contains("--events and --frames"), "{e}");
        let e = check_outputs(&[("--out", &input)], &[("--data", &input)]).unwrap_err();
        assert!(e.contains("--out") && e.contains("--data"), "{e}");
        assert!(check_outputs(&[("--events", Path::new("/dev/null")), ("--frames", Path::new("/dev/null"))], &[]).is_ok());
        assert!(check_outputs(&[("--events", &a), ("--frames", &dir.join("b.jsonl"))], &[("--data", &input)]).is_ok());
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn staged_files_appear_together_or_not_at_all() {
        let dir = scratch("staged");
        std::fs::write(dir.join("report.json"), b"old").unwrap();
        let failed: Result<(), std::io::Error> = write_staged(&dir, |d| {
            std::fs::write(d.join("report.json"), b"new")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(dir.join("report.json")).unwrap(), b"old", "nothing moved");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "no staging folder left");
        write_staged::<std::io::Error>(&dir, |d| {
            std::fs::write(d.join("report.json"), b"new")?;
            std::fs::write(d.join("report.md"), b"md")
        })
        .unwrap();
        assert_eq!(std::fs::read(dir.join("report.json")).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2);
        std::fs::remove_dir_all(dir).unwrap();
    }
}
