//! Opening nodes and services the one way every vservo process must.
//!
//! - Nodes get [`SignalHandlingMode::Disabled`] (signal-hook owns SIGINT/SIGTERM, NOTES.md) and an
//!   explicit default [`Config`], so iceoryx2 never looks for a config file and never prints its
//!   "no config file" warning. [`Ipc::init_logging`] sets iceoryx2's log level to `warn` unless
//!   `IOX2_LOG_LEVEL` says otherwise.
//! - Every service is opened with `open_or_create_with_attributes`, requiring
//!   [`crate::SCHEMA_ATTRIBUTE`] = [`SCHEMA_VERSION`]; a mismatch becomes
//!   [`IpcError::SchemaMismatch`].
//! - All processes use the same quality of service (below), so whichever starts first creates
//!   the service and the others' requirements are met.
//! - Node names are `<role>@<prefix>`, so [`cleanup_stale`] can find the dead nodes of one prefix.
//! - [`IpcBuilder::exclusive`]: one live node of a role per prefix (the daemon, the plant). The
//!   check and the node's creation run under one machine-wide `flock`
//!   ([`START_LOCK_FILE`] in iceoryx2's root folder), so of two processes starting at once exactly
//!   one creates its node and the other finds it alive and is refused ([`IpcError::Busy`]).

use crate::{Prefix, Topic, SCHEMA_ATTRIBUTE, SCHEMA_VERSION};
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue, AttributeVerifier};
use std::time::Duration;

/// The iceoryx2 service flavour of every vservo port (inter-process, single-threaded ports).
pub type Svc = ipc::Service;
/// A publisher of a [`Topic`].
pub type Pub<T> = Publisher<Svc, T, ()>;
/// A subscriber of a [`Topic`].
pub type Sub<T> = Subscriber<Svc, T, ()>;

/// Quality of service shared by every process.
pub mod qos {
    /// Samples a late subscriber receives (the latest state survives a restart of the reader).
    pub const HISTORY: usize = 1;
    /// Subscriber queue; on overflow the oldest sample is replaced (safe overflow).
    pub const SUBSCRIBER_BUFFER: usize = 16;
    /// Publishers per topic (one writer, room for a restart overlap or a test).
    pub const MAX_PUBLISHERS: usize = 4;
    /// Subscribers per topic (daemon, tools, loggers, tests), unless [`SUBSCRIBERS_ENV`] says
    /// otherwise.
    pub const MAX_SUBSCRIBERS: usize = 16;
    /// The environment variable that sets the subscribers per topic, in
    /// `1..=`[`SUBSCRIBERS_LIMIT`]; every process of a prefix must see the same value (the first
    /// to open a service creates it with its value, and a later one asking for more is refused).
    pub const SUBSCRIBERS_ENV: &str = "VSERVO_MAX_SUBSCRIBERS";
    /// Largest [`SUBSCRIBERS_ENV`].
    pub const SUBSCRIBERS_LIMIT: usize = 256;

    /// The subscribers per topic: [`SUBSCRIBERS_ENV`] if set (checked), else [`MAX_SUBSCRIBERS`].
    pub fn subscribers() -> Result<usize, super::IpcError> {
        match std::env::var(SUBSCRIBERS_ENV) {
            Err(_) => Ok(MAX_SUBSCRIBERS),
            Ok(v) => v
                .trim()
                .parse::<usize>()
                .ok()
                .filter(|n| (1..=SUBSCRIBERS_LIMIT).contains(n))
                .ok_or_else(|| {
                    super::IpcError::Config(format!(
                        "{SUBSCRIBERS_ENV}={v:?}: expected a count in [1, {SUBSCRIBERS_LIMIT}]"
                    ))
                }),
        }
    }

    /// Nodes per service for `subscribers` subscribers (room for the publishers and tools).
    pub fn nodes(subscribers: usize) -> usize {
        MAX_NODES.max(subscribers + 16)
    }
    /// Nodes per service.
    pub const MAX_NODES: usize = 32;
    /// Notifiers and listeners per event.
    pub const MAX_EVENT_PORTS: usize = 16;
    /// Clients of a control service.
    pub const MAX_CLIENTS: usize = 16;
    /// Servers of a control service.
    pub const MAX_SERVERS: usize = 2;
    /// Segments the daemon client preallocates (the slice grows by powers of two).
    pub const INITIAL_SEGMENTS: usize = 256;
}

/// What went wrong while talking iceoryx2.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The prefix is not usable as a service-name prefix.
    #[error("invalid prefix {0:?}: {1}")]
    Prefix(String, &'static str),
    /// A process of another schema version created the service.
    #[error(
        "schema version mismatch on service \"{service}\": this build speaks v{ours}, the service \
         was created by a build speaking {theirs}; stop every vservo process on this prefix and \
         start them from one build"
    )]
    SchemaMismatch {
        service: String,
        ours: u32,
        theirs: String,
    },
    /// The service exists without the `vservo.schema_version` attribute: a foreign client (an
    /// iceoryx2 Python or C program, `iox2`) created it first with a plain `open_or_create()`.
    #[error(
        "service \"{service}\" was created without the attribute {attribute} = {ours}, so not by \
         vservo: a foreign client (e.g. iceoryx2's Python open_or_create()) created it first. Start \
         vservo-plant and vservo-daemon before such clients, or have the client create it with \
         the attribute (ipc-schema/README.md), then stop every process on this prefix and start \
         again"
    )]
    ForeignService {
        service: String,
        attribute: &'static str,
        ours: u32,
    },
    /// An iceoryx2 call failed.
    #[error("iceoryx2: cannot {what} \"{service}\": {detail}")]
    Iceoryx {
        what: &'static str,
        service: String,
        detail: String,
    },
    /// No server answers on a control service.
    #[error("no server on \"{0}\" (is the process running with this prefix?)")]
    NoServer(String),
    /// A server did not answer in time.
    #[error("no answer on \"{0}\" within {1:?}")]
    Timeout(String, Duration),
    /// An exclusive role is already held by a live process on the prefix.
    #[error(
        "another {role} is running on prefix {prefix}: pid {pid} ({executable}), iceoryx2 node \
         \"{node}\"; one {role} per prefix: stop that process first, or use another --prefix"
    )]
    Busy {
        role: String,
        prefix: String,
        node: String,
        pid: i32,
        executable: String,
    },
    /// A setting of the iceoryx2 connection is invalid (an environment variable, a config file).
    #[error("{0}")]
    Config(String),
    /// iceoryx2's folders belong to another user than this process's (`crate::access`).
    #[error("{}", crate::access::message(path, owner, *owner_uid, *mode, me, *me_uid, root))]
    Access {
        path: String,
        owner: String,
        owner_uid: u32,
        mode: u32,
        me: String,
        me_uid: u32,
        root: String,
    },
    /// The start lock of [`IpcBuilder::exclusive`] could not be taken.
    #[error("cannot take the start lock {path}: {detail}")]
    StartLock { path: String, detail: String },
}

pub(crate) fn ice(what: &'static str, service: &str, e: impl std::fmt::Debug) -> IpcError {
    IpcError::Iceoryx {
        what,
        service: service.to_string(),
        detail: format!("{e:?}"),
    }
}

/// The iceoryx2 config every vservo process uses: iceoryx2's own global config, so vservo,
/// `iox2` and the Python bindings see the same services. It is the file given to
/// [`use_config_file`] (`--iceoryx2-config FILE`), else the first of iceoryx2's standard lookup:
/// `config/iceoryx2.toml` (relative to the working directory), the user's
/// `~/.config/iceoryx2/iceoryx2.toml`, `/etc/iceoryx2/iceoryx2.toml`, else its defaults.
pub fn config() -> Config {
    Config::global_config().clone()
}

/// The environment variable naming the iceoryx2 config file ([`init_config`]); a process that
/// was given `--iceoryx2-config` sets it, so the children it starts use the same file.
pub const CONFIG_ENV: &str = "VSERVO_ICEORYX2_CONFIG";

/// Chooses this process's iceoryx2 config, first thing in `main`: the file `flag`
/// (`--iceoryx2-config FILE`), else the file [`CONFIG_ENV`] names, else iceoryx2's standard
/// lookup ([`config`]). A given file that cannot be read is an error naming it.
pub fn init_config(flag: Option<&std::path::Path>) -> Result<(), IpcError> {
    let from_env = std::env::var_os(CONFIG_ENV).map(std::path::PathBuf::from);
    let Some(path) = flag.map(std::path::Path::to_path_buf).or(from_env) else {
        return Ok(());
    };
    use_config_file(&path)?;
    // children inherit it (set while the process is still single-threaded, at the top of main)
    std::env::set_var(CONFIG_ENV, &path);
    Ok(())
}

/// Makes `path` the iceoryx2 config of this process. Call it before any other iceoryx2 use; an
/// error names the file and the cause.
pub fn use_config_file(path: &std::path::Path) -> Result<(), IpcError> {
    use std::os::unix::ffi::OsStrExt;
    let fail = |m: String| IpcError::Config(format!("iceoryx2 config {}: {m}", path.display()));
    if !path.is_file() {
        return Err(fail("no such file".into()));
    }
    let fp = iceoryx2::prelude::FilePath::new(path.as_os_str().as_bytes())
        .map_err(|e| fail(format!("not a usable path ({e:?})")))?;
    Config::setup_global_config_from_file(&fp).map_err(|e| fail(format!("{e:?}")))?;
    Ok(())
}

/// Result of a stale-resource cleanup.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes found (of the prefix, or all).
    pub dead: usize,
    /// Dead nodes whose resources were removed here.
    pub cleaned: usize,
    /// Dead nodes another process was already cleaning, or that were already clean.
    pub already: usize,
    /// Dead nodes that could not be cleaned (e.g. permissions).
    pub failed: usize,
}

fn cleanup_impl(filter: Option<&Prefix>) -> Result<CleanupReport, IpcError> {
    let cfg = config();
    let suffix = filter.map(|p| format!("@{p}"));
    let mut dead = Vec::new();
    Node::<Svc>::list(&cfg, |state| {
        if let NodeState::Dead(view) = state {
            let ours = match (&suffix, view.details()) {
                (None, _) => true,
                (Some(s), Some(d)) => d.name().as_str().ends_with(s.as_str()),
                (Some(_), None) => false,
            };
            if ours {
                dead.push(view);
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ice("list nodes of", filter.map_or("*", |p| p.as_str()), e))?;
    let mut r = CleanupReport {
        dead: dead.len(),
        ..CleanupReport::default()
    };
    for view in dead {
        use iceoryx2::node::NodeCleanupFailure as F;
        match view.try_remove_stale_resources() {
            Ok(()) => r.cleaned += 1,
            Err(F::ResourcesAlreadyCleanedUp | F::AnotherInstanceIsCleaningUpTheNode) => {
                r.already += 1
            }
            Err(_) => r.failed += 1,
        }
    }
    Ok(r)
}

/// Where iceoryx2's POSIX shared memory lives on Linux (`shm_open` names).
const SHM_DIR: &str = "/dev/shm";

/// A kind of iceoryx2 file whose creation a SIGKILL can leave unfinished forever.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Unfinished {
    /// A service's dynamic config (`/dev/shm/<prefix>*.dynamic`): size 0 and not readable yet.
    /// iceoryx2 0.10 waits forever to open one (`posix_shared_memory.rs`: `MappingSizeIsZero`
    /// has no time-out), and every node creation on the machine cleans every dead node, opening
    /// its services: one process killed while it created a service made every later start hang,
    /// on any prefix.
    DynamicConfig,
    /// A service's static config (`<root>/services/<prefix>*.service`) still in its creation mode
    /// (0600; a finished one is read-only). Opening the service fails with `HangsInCreation`
    /// forever, so the next daemon or plant on that prefix could not start.
    StaticConfig,
}

impl Unfinished {
    fn suffix(self) -> &'static str {
        match self {
            Unfinished::DynamicConfig => ".dynamic",
            Unfinished::StaticConfig => ".service",
        }
    }

    fn matches(self, m: &std::fs::Metadata) -> bool {
        use std::os::unix::fs::PermissionsExt;
        let mode = m.permissions().mode() & 0o777;
        m.is_file()
            && match self {
                Unfinished::DynamicConfig => m.len() == 0 && mode & 0o400 == 0,
                Unfinished::StaticConfig => mode == 0o600,
            }
    }
}

/// Removes the iceoryx2 files whose creator died before finishing them ([`Unfinished`]), older
/// than iceoryx2's creation time-out (after it, iceoryx2 itself treats them as hung); returns how
/// many. One younger than the time-out is waited for (at most that long; a live creator finishes
/// in microseconds) and removed if still unfinished.
pub(crate) fn remove_unfinished(cfg: &Config) -> usize {
    let prefix = cfg.global.prefix.to_string();
    let timeout = cfg.global.creation_timeout;
    let services = std::path::PathBuf::from(cfg.global.service_dir().to_string());
    remove_unfinished_in(
        std::path::Path::new(SHM_DIR),
        Unfinished::DynamicConfig,
        &prefix,
        timeout,
    ) + remove_unfinished_in(&services, Unfinished::StaticConfig, &prefix, timeout)
}

pub(crate) fn remove_unfinished_in(
    dir: &std::path::Path,
    kind: Unfinished,
    prefix: &str,
    timeout: Duration,
) -> usize {
    // Some(age) of an unfinished file, None for anything else
    let unfinished = |p: &std::path::Path| -> Option<Duration> {
        let m = std::fs::metadata(p).ok()?;
        kind.matches(&m)
            .then(|| m.modified().ok()?.elapsed().ok())
            .flatten()
    };
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    let candidates: Vec<(std::path::PathBuf, Duration)> = rd
        .filter_map(|e| e.ok())
        .filter(|e| {
            let n = e.file_name();
            let n = n.to_string_lossy();
            n.starts_with(prefix) && n.ends_with(kind.suffix())
        })
        .filter_map(|e| unfinished(&e.path()).map(|age| (e.path(), age)))
        .collect();
    if let Some(youngest) = candidates.iter().map(|c| c.1).min() {
        if youngest < timeout {
            std::thread::sleep(timeout - youngest);
        }
    }
    let mut removed = 0;
    for (p, _) in candidates {
        if unfinished(&p).is_some_and(|age| age >= timeout) && std::fs::remove_file(&p).is_ok() {
            eprintln!(
                "note: removed {}: its creator died before finishing it (iceoryx2 would wait \
                 for it, or refuse the service, forever)",
                p.display()
            );
            removed += 1;
        }
    }
    removed
}

/// Removes the resources of dead nodes of this prefix (a process killed by SIGKILL leaves its
/// node, ports and shared memory behind). Safe to call while other runs are alive.
pub fn cleanup_stale(prefix: &Prefix) -> Result<CleanupReport, IpcError> {
    cleanup_impl(Some(prefix))
}

/// Removes the resources of every dead iceoryx2 node on this machine (any prefix).
pub fn cleanup_all_stale() -> Result<CleanupReport, IpcError> {
    cleanup_impl(None)
}

/// The lock file, in iceoryx2's root folder, that serialises the start check of
/// [`IpcBuilder::exclusive`] on this machine.
pub const START_LOCK_FILE: &str = "vservo-start.lock";

/// Takes the machine-wide start lock (held for a list of the nodes and one node creation).
fn start_lock(cfg: &Config) -> Result<crate::supervise::FileLock, IpcError> {
    let dir = std::path::PathBuf::from(cfg.global.root_path().to_string());
    let path = dir.join(START_LOCK_FILE);
    let fail = |e: std::io::Error| IpcError::StartLock {
        path: path.display().to_string(),
        detail: e.to_string(),
    };
    std::fs::create_dir_all(&dir).map_err(fail)?;
    let Some(lock) =
        crate::supervise::FileLock::wait_at_most(&path, START_LOCK_TIMEOUT).map_err(fail)?
    else {
        let holder = crate::supervise::read_note(&path);
        return Err(IpcError::StartLock {
            path: path.display().to_string(),
            detail: format!(
                "held for more than {} s by another vservo start ({}); if that process is stuck, \
                 stop it",
                START_LOCK_TIMEOUT.as_secs(),
                if holder.is_empty() {
                    "unknown"
                } else {
                    &holder
                }
            ),
        });
    };
    // who holds it, for the message of one that times out
    let _ = lock.write_note(&format!("pid {}", std::process::id()));
    Ok(lock)
}

/// How long a start waits for the machine-wide start lock (a start holds it for milliseconds).
pub const START_LOCK_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// A live process holding a node `<role>@<prefix>`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Owner {
    /// Its process id.
    pub pid: i32,
    /// The node's name, `<role>@<prefix>`.
    pub node: String,
    /// Its executable's file name.
    pub executable: String,
}

/// The live process, if any, with a node of `role` on `prefix` (the first one found): who
/// [`IpcBuilder::exclusive`] refuses to start next to.
pub fn live_owner(prefix: &Prefix, role: &str) -> Result<Option<Owner>, IpcError> {
    live_owner_in(&config(), prefix, role)
}

fn live_owner_in(cfg: &Config, prefix: &Prefix, role: &str) -> Result<Option<Owner>, IpcError> {
    let name = format!("{role}@{prefix}");
    let mut owner = None;
    Node::<Svc>::list(cfg, |state| {
        if let NodeState::Alive(view) = state {
            if let Some(d) = view.details() {
                if d.name().as_str() == name {
                    owner = Some(Owner {
                        pid: d.process_id().value(),
                        node: name.clone(),
                        executable: d.executable().to_string(),
                    });
                    return CallbackProgression::Stop;
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ice("list nodes of", prefix.as_str(), e))?;
    Ok(owner)
}

/// Builder of an [`Ipc`].
#[derive(Debug, Clone)]
pub struct IpcBuilder {
    prefix: Prefix,
    role: String,
    cleanup: bool,
    exclusive: bool,
    signals: SignalHandlingMode,
}

impl IpcBuilder {
    /// A node for `role` (e.g. "vservo-plant") on `prefix`.
    pub fn new(prefix: &Prefix, role: &str) -> IpcBuilder {
        IpcBuilder {
            prefix: prefix.clone(),
            role: role.to_string(),
            cleanup: true,
            exclusive: false,
            signals: SignalHandlingMode::Disabled,
        }
    }

    /// Clean the dead nodes of the prefix before creating the node (default: yes).
    pub fn cleanup_stale(mut self, yes: bool) -> IpcBuilder {
        self.cleanup = yes;
        self
    }

    /// Refuse to start when a live process already has a node of this role on the prefix
    /// ([`IpcError::Busy`], naming its pid and node); dead ones are cleaned first as usual. The
    /// check and the creation hold the machine-wide start lock ([`START_LOCK_FILE`]), so two
    /// processes starting at once cannot both pass (default: no).
    pub fn exclusive(mut self) -> IpcBuilder {
        self.exclusive = true;
        self
    }

    /// iceoryx2's own signal handling (default: [`SignalHandlingMode::Disabled`]).
    pub fn signal_handling(mut self, mode: SignalHandlingMode) -> IpcBuilder {
        self.signals = mode;
        self
    }

    /// Creates the node.
    pub fn create(self) -> Result<Ipc, IpcError> {
        let subscribers = qos::subscribers()?;
        let cfg = config();
        // before anything is created or removed: one user owns iceoryx2's files
        crate::access::check(&cfg)?;
        // before anything that lists or cleans nodes (iceoryx2's node creation does)
        remove_unfinished(&cfg);
        // held until the node exists (dropped at the end of this function)
        let _start = if self.exclusive {
            Some(start_lock(&cfg)?)
        } else {
            None
        };
        let cleanup = if self.cleanup {
            Some(cleanup_stale(&self.prefix)?)
        } else {
            None
        };
        let name = format!("{}@{}", self.role, self.prefix);
        let node_name = NodeName::new(&name).map_err(|e| ice("name node", &name, e))?;
        if self.exclusive {
            if let Some(o) = live_owner_in(&cfg, &self.prefix, &self.role)? {
                return Err(IpcError::Busy {
                    role: self.role,
                    prefix: self.prefix.to_string(),
                    node: o.node,
                    pid: o.pid,
                    executable: o.executable,
                });
            }
        }
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .signal_handling_mode(self.signals)
            .create::<Svc>()
            .map_err(|e| ice("create node", &name, e))?;
        Ok(Ipc {
            node,
            prefix: self.prefix,
            config: cfg,
            cleanup,
            subscribers,
        })
    }
}

/// A node on one prefix, and the factory of every vservo port.
#[derive(Debug)]
pub struct Ipc {
    pub(crate) node: Node<Svc>,
    prefix: Prefix,
    config: Config,
    cleanup: Option<CleanupReport>,
    /// Subscribers per topic ([`qos::subscribers`]).
    subscribers: usize,
}

impl Ipc {
    /// Shorthand for [`IpcBuilder::new`].
    pub fn builder(prefix: &Prefix, role: &str) -> IpcBuilder {
        IpcBuilder::new(prefix, role)
    }

    /// Sets iceoryx2's log level to `warn`, unless `IOX2_LOG_LEVEL` is set. Call once at start.
    pub fn init_logging() {
        set_log_level_from_env_or(LogLevel::Warn);
    }

    /// The node.
    pub fn node(&self) -> &Node<Svc> {
        &self.node
    }

    /// The prefix.
    pub fn prefix(&self) -> &Prefix {
        &self.prefix
    }

    /// What the stale cleanup at creation found (None when it was switched off).
    pub fn cleanup_report(&self) -> Option<CleanupReport> {
        self.cleanup
    }

    pub(crate) fn service_name(&self, suffix: &str) -> Result<(String, ServiceName), IpcError> {
        let s = self.prefix.service(suffix);
        let n = ServiceName::new(&s).map_err(|e| ice("name service", &s, e))?;
        Ok((s, n))
    }

    pub(crate) fn verifier(&self, service: &str) -> Result<AttributeVerifier, IpcError> {
        let key = AttributeKey::try_from(SCHEMA_ATTRIBUTE)
            .map_err(|e| ice("define attribute of", service, e))?;
        let value = AttributeValue::try_from(SCHEMA_VERSION.to_string().as_str())
            .map_err(|e| ice("define attribute of", service, e))?;
        AttributeVerifier::new()
            .require(&key, &value)
            .map_err(|e| ice("define attribute of", service, e))
    }

    /// Turns an open failure into [`IpcError::SchemaMismatch`] when the existing service was
    /// made by another schema version (or with another payload layout), else a plain error.
    pub(crate) fn open_failure(
        &self,
        service: &str,
        name: &ServiceName,
        pattern: MessagingPattern,
        e: impl std::fmt::Debug,
    ) -> IpcError {
        let detail = format!("{e:?}");
        if let Ok(Some(details)) = Svc::details(name, &self.config, pattern) {
            let attrs = details.static_details.attributes();
            let theirs = AttributeKey::try_from(SCHEMA_ATTRIBUTE)
                .ok()
                .and_then(|k| attrs.key_value(&k, 0).map(|v| v.to_string()));
            match theirs {
                Some(v) if v != SCHEMA_VERSION.to_string() => {
                    return IpcError::SchemaMismatch {
                        service: service.to_string(),
                        ours: SCHEMA_VERSION,
                        theirs: format!("v{v}"),
                    }
                }
                None => {
                    return IpcError::ForeignService {
                        service: service.to_string(),
                        attribute: SCHEMA_ATTRIBUTE,
                        ours: SCHEMA_VERSION,
                    }
                }
                Some(_) if detail.contains("IncompatibleTypes") => {
                    return IpcError::SchemaMismatch {
                        service: service.to_string(),
                        ours: SCHEMA_VERSION,
                        theirs: format!(
                            "v{SCHEMA_VERSION} with a different payload layout (a message was \
                             changed without bumping SCHEMA_VERSION)"
                        ),
                    }
                }
                Some(_) => {}
            }
        }
        IpcError::Iceoryx {
            what: "open",
            service: service.to_string(),
            detail,
        }
    }

    fn pubsub<T: Topic>(
        &self,
    ) -> Result<
        (
            String,
            iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>,
        ),
        IpcError,
    > {
        let (s, name) = self.service_name(T::SERVICE)?;
        let factory = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(qos::HISTORY)
            .subscriber_max_buffer_size(qos::SUBSCRIBER_BUFFER)
            .enable_safe_overflow(true)
            .max_publishers(qos::MAX_PUBLISHERS)
            .max_subscribers(self.subscribers)
            .max_nodes(qos::nodes(self.subscribers))
            .open_or_create_with_attributes(&self.verifier(&s)?)
            .map_err(|e| self.open_failure(&s, &name, MessagingPattern::PublishSubscribe, e))?;
        Ok((s, factory))
    }

    /// A publisher of `T` on `<prefix>/<T::SERVICE>`.
    pub fn publisher<T: Topic>(&self) -> Result<Pub<T>, IpcError> {
        let (s, f) = self.pubsub::<T>()?;
        f.publisher_builder()
            .create()
            .map_err(|e| ice("create a publisher on", &s, e))
    }

    /// A subscriber of `T` (it receives the latest sample published before it connected).
    pub fn subscriber<T: Topic>(&self) -> Result<Sub<T>, IpcError> {
        let (s, f) = self.pubsub::<T>()?;
        f.subscriber_builder()
            .buffer_size(qos::SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| ice("create a subscriber on", &s, e))
    }

    fn event(
        &self,
        suffix: &str,
    ) -> Result<
        (
            String,
            iceoryx2::service::port_factory::event::PortFactory<Svc>,
        ),
        IpcError,
    > {
        let (s, name) = self.service_name(suffix)?;
        let f = self
            .node
            .service_builder(&name)
            .event()
            .max_notifiers(qos::MAX_EVENT_PORTS)
            .max_listeners(qos::MAX_EVENT_PORTS)
            .max_nodes(qos::MAX_NODES)
            .open_or_create_with_attributes(&self.verifier(&s)?)
            .map_err(|e| self.open_failure(&s, &name, MessagingPattern::Event, e))?;
        Ok((s, f))
    }

    /// A notifier on the event `<prefix>/<suffix>` ([`crate::service::PLANT_TICK`] or
    /// [`crate::service::DAEMON_TICK`]).
    pub fn notifier(&self, suffix: &str) -> Result<Notifier<Svc>, IpcError> {
        let (s, f) = self.event(suffix)?;
        f.notifier_builder()
            .create()
            .map_err(|e| ice("create a notifier on", &s, e))
    }

    /// A listener on the event `<prefix>/<suffix>`.
    pub fn listener(&self, suffix: &str) -> Result<Listener<Svc>, IpcError> {
        let (s, f) = self.event(suffix)?;
        f.listener_builder()
            .create()
            .map_err(|e| ice("create a listener on", &s, e))
    }
}
