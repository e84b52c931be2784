//! Domains: isolated iceoryx2 worlds on one machine. Every process of ours
//! belongs to one, chosen by `--domain NAME` or `ANTICIPATE_DOMAIN`, by
//! default one per Unix user (`user<uid>`), so that two users never meet
//! and a user's tools find their own pipelines without a flag. A domain is
//! iceoryx2's own mechanism (its `examples/rust/domains`): a root folder
//! for the service and node files and a prefix for the shared-memory files.

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, Path as IoxPath, SemanticString};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::OnceLock;

/// The environment variable that names the domain (as `--domain` does).
pub const DOMAIN_ENV: &str = "ANTICIPATE_DOMAIN";

/// Longest domain name (it is part of file names).
const MAX_LEN: usize = 32;

/// The start of a domain's root folder's name (in the temporary folder).
const ROOT_PREFIX: &str = "anticipate-";

/// A domain's name: 1 to 32 of `A-Z a-z 0-9 _ -`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Domain(String);

impl FromStr for Domain {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let ok = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
        if s.is_empty() || s.len() > MAX_LEN || !s.chars().all(ok) {
            return Err(format!(
                "domain {s:?} must be 1 to {MAX_LEN} of the characters A-Z a-z 0-9 _ -"
            ));
        }
        Ok(Self(s.to_owned()))
    }
}

impl fmt::Display for Domain {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl Domain {
    /// This user's own domain, `user<uid>`.
    pub fn for_user() -> Self {
        Self(format!("user{}", rustix::process::getuid().as_raw()))
    }

    /// `ANTICIPATE_DOMAIN` if it is set, else this user's own domain.
    pub fn from_env() -> Result<Self, String> {
        match std::env::var(DOMAIN_ENV) {
            Ok(v) => v.parse().map_err(|e| format!("{DOMAIN_ENV}: {e}")),
            Err(_) => Ok(Self::for_user()),
        }
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// iceoryx2's root folder for this domain (its service and node files).
    pub fn root_path(&self) -> PathBuf {
        std::env::temp_dir().join(format!("{ROOT_PREFIX}{}", self.0))
    }

    /// iceoryx2's prefix of this domain's files (in /dev/shm, among others).
    pub fn prefix(&self) -> String {
        format!("anticipate_{}_", self.0)
    }

    /// The iceoryx2 configuration of this domain: iceoryx2's defaults but
    /// for the root folder and the prefix, with dead nodes cleaned up.
    pub fn config(&self) -> Config {
        let mut c = Config::default();
        c.global.node.cleanup_dead_nodes_on_creation = true;
        c.global.node.cleanup_dead_nodes_on_destruction = true;
        // Both are short ASCII by construction (see `FromStr`).
        if let Ok(p) = FileName::new(self.prefix().as_bytes()) {
            c.global.prefix = p;
        }
        let mut root = self.root_path().display().to_string();
        root.push('/');
        if let Ok(p) = IoxPath::new(root.as_bytes()) {
            c.global.set_root_path(&p);
        }
        c
    }

    /// The configuration as an iceoryx2 TOML file, for `iox2` (`iox2
    /// --config FILE`, or as `$HOME/.config/iceoryx2/iceoryx2.toml`) and
    /// the language bindings (`iceoryx2.config.from_file`).
    pub fn iceoryx2_toml(&self) -> String {
        let body = toml::to_string(&self.config()).unwrap_or_default();
        format!(
            "# iceoryx2 configuration of the anticipate domain {:?}\n# (written by `anticipate domain {} --iceoryx2-config`)\n{body}",
            self.0, self.0
        )
    }

    /// Why this user cannot use the domain's root folder, if it cannot: the
    /// path, its owner and mode, and what to do. (A folder of another user
    /// with a name of our domain is the usual cause.)
    pub fn access_problem(&self) -> Option<String> {
        let root = self.root_path();
        let me = rustix::process::getuid().as_raw();
        let owner = |p: &Path| -> Option<(u32, u32)> {
            use std::os::unix::fs::MetadataExt;
            std::fs::metadata(p)
                .ok()
                .map(|m| (m.uid(), m.mode() & 0o7777))
        };
        let writable = |p: &Path| rustix::fs::access(p, rustix::fs::Access::WRITE_OK).is_ok();
        for p in [root.clone(), root.join("services"), root.join("nodes")] {
            if let Some((uid, mode)) = owner(&p)
                && !writable(&p)
            {
                return Some(format!(
                    "iceoryx2's folder {} of domain {} belongs to uid {uid} (mode {mode:04o}) and this user (uid {me}) cannot write in it: use another domain (--domain NAME or {DOMAIN_ENV}; yours by default is {}), or have uid {uid} remove the folder",
                    p.display(),
                    self.0,
                    Self::for_user()
                ));
            }
        }
        let shm = Path::new("/dev/shm");
        if shm.is_dir() && !writable(shm) {
            return Some(format!(
                "this user (uid {me}) cannot write in /dev/shm, where iceoryx2 keeps the shared memory: mount it writable for all (mode 1777)"
            ));
        }
        None
    }

    /// Removes this domain's services' dynamic configs (in /dev/shm) that
    /// are empty and older than `older_than`, and says how many. A process
    /// killed between creating a service's shared memory and sizing it
    /// leaves one; iceoryx2 0.10 then waits without end on it in
    /// `Service::list` (posix_shared_memory's open retries an empty mapping
    /// with no timeout), so every tool or launch that lists the domain's
    /// services hung until the file went. A creator sizes it within
    /// microseconds: an empty one older than a few seconds has no creator.
    pub fn remove_empty_dynamic_configs(&self, older_than: std::time::Duration) -> usize {
        let suffix = self.config().global.service.dynamic_config_storage_suffix;
        let stale = |m: &std::fs::Metadata| {
            m.is_file()
                && m.len() == 0
                && m.modified()
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age > older_than)
        };
        self.shm_files(suffix.as_bytes())
            .into_iter()
            .filter(|e| e.metadata().is_ok_and(|m| stale(&m)))
            .filter(|e| std::fs::remove_file(e.path()).is_ok())
            .count()
    }

    /// Removes what iceoryx2 keeps of a domain that no process uses any
    /// more: its folder, and its node counter in /dev/shm (`<prefix>...
    /// _node.<version>.global_mgmt`, 16 bytes, which iceoryx2 0.10 keeps
    /// for every domain ever used and never removes). For a connecting
    /// tool's private domain at the tool's end: each `--connect` left one
    /// such file behind for good.
    pub fn remove_unused(&self) {
        let suffix = self.config().global.node.global_mgmt_suffix;
        self.remove_with(suffix.as_bytes());
    }

    /// Removes this domain's folder and its files in /dev/shm whose names
    /// end in `suffix` (all of them for an empty one).
    fn remove_with(&self, suffix: &[u8]) {
        let _ = std::fs::remove_dir_all(self.root_path());
        for e in self.shm_files(suffix) {
            let _ = std::fs::remove_file(e.path());
        }
    }

    /// Removes the private domains `<tag><pid>` (a `--connect` tool's,
    /// `remote<pid>`) of processes that are gone and that no live node
    /// uses, with every file of theirs: a tool's own end removes its domain,
    /// but one killed (`kill -9`, a crash) left its topics' shared memory in
    /// /dev/shm (1.2 MB for a `tap percept`, more with frames) and its
    /// folder for good. Says how many it removed.
    pub fn remove_dead_private(tag: &str) -> usize {
        let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
            return 0;
        };
        let dead = |pid: i32| {
            rustix::process::Pid::from_raw(pid).is_some_and(|p| {
                rustix::process::test_kill_process(p) == Err(rustix::io::Errno::SRCH)
            })
        };
        let mut removed = 0;
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(rest) = name
                .strip_prefix(ROOT_PREFIX)
                .and_then(|n| n.strip_prefix(tag))
            else {
                continue;
            };
            // Only the canonical `<tag><pid>` (not `+12` or `012`, another
            // domain's folder than the pid's).
            let Some(pid) = rest.parse::<i32>().ok().filter(|p| p.to_string() == rest) else {
                continue;
            };
            let Ok(d) = format!("{tag}{pid}").parse::<Domain>() else {
                continue;
            };
            if dead(pid) && super::all_live_nodes(&d).is_empty() {
                d.remove_with(b"");
                removed += 1;
            }
        }
        removed
    }

    /// This domain's files in /dev/shm whose names end in `suffix`.
    fn shm_files(&self, suffix: &[u8]) -> Vec<std::fs::DirEntry> {
        let (prefix, suffix) = (self.prefix(), String::from_utf8_lossy(suffix));
        let Ok(entries) = std::fs::read_dir("/dev/shm") else {
            return Vec::new();
        };
        entries
            .flatten()
            .filter(|e| {
                let name = e.file_name();
                let name = name.to_string_lossy();
                name.starts_with(&prefix) && name.ends_with(&*suffix)
            })
            .collect()
    }
}

static CURRENT: OnceLock<Domain> = OnceLock::new();

/// Sets this process's domain (a binary does, from `--domain`, before it
/// opens anything). The first call wins; later ones return false.
pub fn set_domain(d: Domain) -> bool {
    CURRENT.set(d).is_ok()
}

/// This process's domain: the one set, else `ANTICIPATE_DOMAIN`, else this
/// user's own.
pub fn domain() -> &'static Domain {
    CURRENT.get_or_init(|| Domain::from_env().unwrap_or_else(|_| Domain::for_user()))
}

/// iceoryx2's failure `e` at start-up, explained: the domain's access
/// problem if there is one (iceoryx2 itself says only `InternalError`).
pub(super) fn explain(e: impl fmt::Debug) -> String {
    match domain().access_problem() {
        Some(p) => p,
        None => format!(
            "{e:?} (domain {}, iceoryx2's folder {}/; IOX2_LOG_LEVEL=Debug shows iceoryx2's own account)",
            domain(),
            domain().root_path().display()
        ),
    }
}

/// The iceoryx2 configuration every port of this process uses. The first
/// call also makes it iceoryx2's global configuration, the one iceoryx2
/// falls back to internally (e.g. to clean up a dead node whose details it
/// cannot read): without that it would look for config files, warn that it
/// found none, and use the default domain.
pub fn config() -> Config {
    static GLOBAL: OnceLock<()> = OnceLock::new();
    GLOBAL.get_or_init(|| {
        // iceoryx2 takes its global configuration from a file only.
        let file =
            std::env::temp_dir().join(format!("anticipate-iceoryx2-{}.toml", std::process::id()));
        if std::fs::write(&file, domain().iceoryx2_toml()).is_ok() {
            if let Ok(p) = iceoryx2::prelude::FilePath::new(file.display().to_string().as_bytes()) {
                let _ = Config::setup_global_config_from_file(&p);
            }
            let _ = std::fs::remove_file(&file);
        }
    });
    domain().config()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn domain(s: &str) -> Domain {
        s.parse().unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn names_are_checked() {
        let _ = domain("lab-1_a");
        for bad in ["", "a/b", "a b", "é", &"x".repeat(33)] {
            match bad.parse::<Domain>() {
                Ok(d) => panic!("{d} was accepted"),
                Err(e) => assert!(e.contains("A-Z a-z 0-9"), "{e}"),
            }
        }
    }

    #[test]
    fn the_config_names_the_domain_and_round_trips() {
        let d = domain("lab");
        let c = d.config();
        assert_eq!(c.global.prefix.as_bytes(), b"anticipate_lab_");
        let root = String::from_utf8_lossy(c.global.root_path().as_bytes()).into_owned();
        assert!(root.ends_with("anticipate-lab/"), "{root}");
        let back: Config = toml::from_str(&d.iceoryx2_toml()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back, c);
    }

    /// A domain's node counter (iceoryx2's `.global_mgmt` file, left when
    /// its last node has gone) and its folder go with `remove_unused`.
    #[test]
    fn an_unused_domain_is_removed_with_its_node_counter() {
        use iceoryx2::prelude::*;
        let d = domain(&format!("unused{}", std::process::id()));
        let counters = || d.shm_files(b".global_mgmt").len();
        drop(
            NodeBuilder::new()
                .config(&d.config())
                .create::<ipc::Service>()
                .unwrap_or_else(|e| panic!("{e:?}")),
        );
        assert_eq!(counters(), 1, "iceoryx2 0.10 keeps a node counter");
        d.remove_unused();
        assert_eq!(counters(), 0);
        assert!(!d.root_path().exists());
    }

    /// The private domain `<tag><pid>` of a process that is killed after
    /// creating a topic there goes, shared memory and all; one whose
    /// process lives stays.
    #[test]
    fn a_killed_processs_private_domain_is_removed_and_a_live_ones_kept() {
        use std::io::BufRead;
        let tag = format!("priv{}x", std::process::id());
        let exe = std::env::current_exe().unwrap_or_else(|e| panic!("{e}"));
        let mut child = std::process::Command::new(exe)
            .args(["--exact", "--ignored", "--nocapture"])
            .arg("ipc::domain::tests::a_process_with_a_topic_in_its_private_domain")
            .env(PRIVATE_TAG_ENV, &tag)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{e}"));
        let dead = domain(&format!("{tag}{}", child.id()));
        let mut lines = std::io::BufReader::new(child.stdout.take().unwrap_or_else(|| panic!()))
            .lines()
            .map_while(Result::ok);
        assert!(lines.any(|l| l == "ready"), "the child made no topic");
        let live_tag = format!("{tag}{}", std::process::id());
        let live = domain(&live_tag);
        let kept = private_topic(&live);
        assert!(dead.shm_files(b"").len() > 2, "the child's files");
        assert_eq!(Domain::remove_dead_private(&tag), 0, "the child lives");
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(Domain::remove_dead_private(&tag), 1);
        assert_eq!(dead.shm_files(b"").len(), 0);
        assert!(!dead.root_path().exists());
        assert!(live.shm_files(b"").len() > 2 && live.root_path().exists());
        drop(kept);
        live.remove_unused();
    }

    /// Set to the tag of the private domain the helper below makes.
    const PRIVATE_TAG_ENV: &str = "ANTICIPATE_TEST_PRIVATE_TAG";

    /// A node, a topic and its publisher in `d`.
    fn private_topic(d: &Domain) -> Box<dyn std::any::Any> {
        use iceoryx2::prelude::*;
        let node = NodeBuilder::new()
            .config(&d.config())
            .create::<ipc::Service>()
            .unwrap_or_else(|e| panic!("{e:?}"));
        let name: ServiceName = "a/topic".try_into().unwrap_or_else(|e| panic!("{e:?}"));
        let service = node
            .service_builder(&name)
            .publish_subscribe::<u64>()
            .create()
            .unwrap_or_else(|e| panic!("{e:?}"));
        let publisher = service
            .publisher_builder()
            .create()
            .unwrap_or_else(|e| panic!("{e:?}"));
        Box::new((publisher, service, node))
    }

    /// The child of the test above (run by it, with `PRIVATE_TAG_ENV`
    /// set): a topic in its private domain, then "ready", then it waits to
    /// be killed.
    #[test]
    #[ignore = "the helper process of a_killed_processs_private_domain_is_removed_and_a_live_ones_kept"]
    fn a_process_with_a_topic_in_its_private_domain() {
        let Ok(tag) = std::env::var(PRIVATE_TAG_ENV) else {
            return;
        };
        let _topic = private_topic(&domain(&format!("{tag}{}", std::process::id())));
        println!("ready");
        std::thread::sleep(std::time::Duration::from_secs(60));
    }

    /// A service whose creator was killed before it sized the dynamic
    /// config (made here by emptying a live one and making it write-only,
    /// as iceoryx2 creates it) no longer makes the domain's service list
    /// wait without end once the sweep has removed it.
    #[test]
    fn an_empty_dynamic_config_is_swept_and_the_list_returns() {
        use iceoryx2::prelude::*;
        use std::os::unix::fs::PermissionsExt;
        use std::time::{Duration, SystemTime};
        let d = domain(&format!("sweep{}", std::process::id()));
        let cfg = d.config();
        let node = NodeBuilder::new()
            .config(&cfg)
            .create::<ipc::Service>()
            .unwrap_or_else(|e| panic!("{e:?}"));
        let name: ServiceName = "half/created"
            .try_into()
            .unwrap_or_else(|e| panic!("{e:?}"));
        let service = node
            .service_builder(&name)
            .publish_subscribe::<u64>()
            .create()
            .unwrap_or_else(|e| panic!("{e:?}"));
        // Killed: nothing of the process removes its files.
        std::mem::forget(service);
        std::mem::forget(node);
        let dynamic: Vec<_> = std::fs::read_dir("/dev/shm")
            .unwrap_or_else(|e| panic!("{e}"))
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                let n = p.file_name().map(|n| n.to_string_lossy().into_owned());
                n.is_some_and(|n| n.starts_with(&d.prefix()) && n.ends_with(".dynamic"))
            })
            .collect();
        assert_eq!(dynamic.len(), 1, "{dynamic:?}");
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&dynamic[0])
            .unwrap_or_else(|e| panic!("{e}"));
        f.set_len(0).unwrap_or_else(|e| panic!("{e}"));
        f.set_modified(SystemTime::now() - Duration::from_secs(60))
            .unwrap_or_else(|e| panic!("{e}"));
        std::fs::set_permissions(&dynamic[0], std::fs::Permissions::from_mode(0o200))
            .unwrap_or_else(|e| panic!("{e}"));
        // A young empty one is left to its creator.
        assert_eq!(d.remove_empty_dynamic_configs(Duration::from_secs(600)), 0);
        assert_eq!(d.remove_empty_dynamic_configs(Duration::from_secs(5)), 1);
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut names = Vec::new();
            let _ = ipc::Service::list(&cfg, |s| {
                names.push(s.static_details.name().as_str().to_owned());
                CallbackProgression::Continue
            });
            let _ = tx.send(names);
        });
        // Not a speed bound: without the sweep the list never returns.
        let names = rx
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|e| panic!("the service list did not return: {e}"));
        assert_eq!(names, ["half/created"]);
        for e in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            if e.file_name().to_string_lossy().starts_with(&d.prefix()) {
                let _ = std::fs::remove_file(e.path());
            }
        }
        let _ = std::fs::remove_dir_all(d.root_path());
    }

    #[test]
    fn two_domains_differ_in_root_and_prefix() {
        let (a, b) = (domain("a"), domain("b"));
        assert_ne!(a.root_path(), b.root_path());
        assert_ne!(a.prefix(), b.prefix());
        assert!(Domain::for_user().as_str().starts_with("user"));
    }
}
