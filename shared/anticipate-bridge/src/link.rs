//! One side of the link: a thread that reads this host's topics and puts
//! them on zenoh (`out`), a thread that takes the other host's from zenoh
//! and publishes them here (`in`), and the liveliness that tells each side
//! whether the other is still there.

use super::inbound::InThread;
use super::out::OutThread;
use super::status::{Shared, lock};
use super::{Facts, LinkSide, key};
use crate::{Failure, fail1};
use anticipate_contract::graph::{self, Pipeline};
use anticipate_contract::topics::{self, Namespace};
use anticipate_ipc::ipc::Mode;
use anticipate_model::output::LinkCounts;
use anyhow::anyhow;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;

impl LinkSide {
    /// Whether `service` runs on this side's host.
    fn here(&self, service: &str) -> bool {
        match self {
            Self::Launcher(plan) => plan.here(service),
            Self::Serve(served) => served.contains(&service),
            Self::Mirror(_) => false,
        }
    }
}

/// Whether the camera's frames cross the link: their writer (the world)
/// is on one host and a stage that reads them (the tracker) on the other.
/// Tools read them where the world is.
fn frames_cross(side: &LinkSide, pipeline: Pipeline) -> bool {
    let writer_here = side.here(pipeline.writer_of(topics::FRAME).unwrap_or_default());
    !matches!(side, LinkSide::Mirror(_))
        && pipeline
            .readers_of_topic(topics::FRAME)
            .any(|r| side.here(r) != writer_here)
}

/// One side of the link, running.
pub struct Link {
    session: zenoh::Session,
    ns: Namespace,
    side: LinkSide,
    status: Shared,
    stop: Arc<AtomicBool>,
    threads: Vec<(JoinHandle<()>, Receiver<()>)>,
    tokens: Mutex<BTreeMap<String, zenoh::liveliness::LivelinessToken>>,
    /// Subscribers and the queryable, undeclared when the link closes.
    keep: Vec<Box<dyn std::any::Any + Send>>,
}

impl Link {
    /// Starts this side's threads and liveliness over `session`; returns
    /// once every port here exists.
    pub fn start(
        session: zenoh::Session,
        ns: &Namespace,
        side: LinkSide,
        facts: &Facts,
    ) -> Result<Self, Failure> {
        let (mode, buffer) = facts.mode();
        let camera = facts.camera()?;
        // This process is part of the launcher's run, camera or not.
        let pipeline = Pipeline {
            camera: camera.is_some(),
            ..Pipeline::of_run(&facts.run)
        };
        let mut out = Vec::new();
        let mut inn = Vec::new();
        let mut stages_away = Vec::new();
        // The frames cross only to a stage that reads them (not to tools:
        // `tap frame` and the others read them on the launcher's host).
        let frames = camera.is_some().then_some(topics::FRAME);
        for topic in pipeline.topics().chain(frames) {
            if topic == topics::FRAME && !frames_cross(&side, pipeline) {
                continue;
            }
            let writer = pipeline.writer_of(topic).unwrap_or_default();
            let away = || pipeline.readers_of_topic(topic).any(|r| !side.here(r));
            if side.here(writer) {
                // Lossless only where a reader over there is part of the run.
                let needed = match &side {
                    LinkSide::Launcher(_) => away(),
                    // The collector is on the launcher's host.
                    _ => true,
                };
                out.push((topic, mode == Mode::LockStep && needed));
                if away() {
                    stages_away.push(topic);
                }
            } else if match &side {
                LinkSide::Serve(_) => pipeline.readers_of_topic(topic).any(|r| side.here(r)),
                LinkSide::Mirror(wanted) => {
                    wanted.is_empty() || wanted.contains(&topic) || topic == topics::DRIVE
                }
                LinkSide::Launcher(_) => true,
            } {
                inn.push(topic);
            }
        }
        let status = Shared::default();
        let stop = Arc::new(AtomicBool::new(false));
        let mut link = Self {
            session,
            ns: ns.clone(),
            side,
            status,
            stop,
            threads: Vec::new(),
            tokens: Mutex::default(),
            keep: Vec::new(),
        };
        let (ready_tx, ready_rx) = sync_channel::<Result<(), String>>(2);
        let mut started = 0;
        if !out.is_empty() {
            let t = OutThread {
                ns: ns.clone(),
                mode,
                buffer,
                topics: out,
                stages_away,
                session: link.session.clone(),
                status: link.status.clone(),
                stop: link.stop.clone(),
            };
            link.spawn("bridge-out", ready_tx.clone(), move |r| t.run(r))?;
            started += 1;
        }
        if !inn.is_empty() {
            let t = InThread {
                ns: ns.clone(),
                // A tool's copy never holds anything up.
                mode: match link.side {
                    LinkSide::Mirror(_) => Mode::RealTime,
                    _ => mode,
                },
                buffer,
                topics: inn,
                run: facts.run.clone(),
                camera,
                start: matches!(link.side, LinkSide::Serve(_)),
                follow: matches!(link.side, LinkSide::Mirror(_)),
                session: link.session.clone(),
                status: link.status.clone(),
                stop: link.stop.clone(),
            };
            link.spawn("bridge-in", ready_tx, move |r| t.run(r))?;
            started += 1;
        }
        for _ in 0..started {
            match ready_rx.recv_timeout(Duration::from_secs(10)) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return Err(fail1(anyhow!(e))),
                Err(_) => {
                    return Err(fail1(anyhow!(
                        "the bridge's ports did not open within 10 s"
                    )));
                }
            }
        }
        link.liveliness(facts)?;
        Ok(link)
    }

    fn spawn(
        &mut self,
        name: &str,
        ready: SyncSender<Result<(), String>>,
        body: impl FnOnce(SyncSender<Result<(), String>>) + Send + 'static,
    ) -> Result<(), Failure> {
        let (done_tx, done_rx) = sync_channel(1);
        let h = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || {
                body(ready);
                let _ = done_tx.send(());
            })
            .map_err(|e| fail1(anyhow!("cannot start the bridge's {name} thread: {e}")))?;
        self.threads.push((h, done_rx));
        Ok(())
    }

    fn liveliness(&mut self, facts: &Facts) -> Result<(), Failure> {
        let err = |what: &str, e: zenoh::Error| super::session::cannot_declare(&what, &e);
        let ns = self.ns.clone();
        match &self.side {
            LinkSide::Launcher(_) => {
                let json = serde_json::to_vec(facts).unwrap_or_default();
                let k = key(&ns, "meta/run");
                let q = self
                    .session
                    .declare_queryable(&k)
                    .callback(move |query| {
                        let _ = query.reply(query.key_expr().clone(), json.clone()).wait();
                    })
                    .wait()
                    .map_err(|e| err(&k, e))?;
                self.keep.push(Box::new(q));
                for (what, is_ready) in [("serve", false), ("ready", true)] {
                    let st = self.status.clone();
                    self.watch(&format!("meta/{what}/*"), move |name, kind| {
                        let mut st = lock(&st);
                        match (kind, is_ready) {
                            (SampleKind::Put, false) => {
                                st.served.insert(name.to_owned());
                            }
                            (SampleKind::Put, true) => {
                                st.ready.insert(name.to_owned());
                            }
                            (SampleKind::Delete, false) => {
                                st.served.remove(name);
                                st.gone.get_or_insert_with(|| name.to_owned());
                            }
                            (SampleKind::Delete, true) => {
                                st.ready.remove(name);
                            }
                        }
                    })?;
                }
                let st = self.status.clone();
                let k = key(&ns, "meta/exit/*");
                let s = self
                    .session
                    .declare_subscriber(&k)
                    .callback(move |s| {
                        let name = s.key_expr().as_str().rsplit('/').next().unwrap_or("");
                        let how = String::from_utf8_lossy(&s.payload().to_bytes()).into_owned();
                        lock(&st).reasons.insert(name.to_owned(), how);
                    })
                    .wait()
                    .map_err(|e| err(&k, e))?;
                self.keep.push(Box::new(s));
                self.token("meta/launcher")?;
            }
            LinkSide::Serve(_) | LinkSide::Mirror(_) => {
                let st = self.status.clone();
                self.watch("meta/launcher", move |_, kind| {
                    if kind == SampleKind::Delete {
                        lock(&st).launcher_gone = true;
                    }
                })?;
                if let LinkSide::Serve(served) = &self.side {
                    for s in served.clone() {
                        self.token(&format!("meta/serve/{s}"))?;
                    }
                }
            }
        }
        Ok(())
    }

    /// Follows the liveliness tokens under `name` (those already there too):
    /// `f` gets the last segment of each token's key and whether it came or went.
    fn watch(
        &mut self,
        name: &str,
        f: impl Fn(&str, SampleKind) + Send + Sync + 'static,
    ) -> Result<(), Failure> {
        let k = key(&self.ns, name);
        let s = self
            .session
            .liveliness()
            .declare_subscriber(&k)
            .history(true)
            .callback(move |s| {
                f(
                    s.key_expr().as_str().rsplit('/').next().unwrap_or(""),
                    s.kind(),
                )
            })
            .wait()
            .map_err(|e| super::session::cannot_declare(&k, &e))?;
        self.keep.push(Box::new(s));
        Ok(())
    }

    fn token(&self, name: &str) -> Result<(), Failure> {
        let k = key(&self.ns, name);
        let t = self
            .session
            .liveliness()
            .declare_token(&k)
            .wait()
            .map_err(|e| super::session::cannot_declare(&k, &e))?;
        self.tokens
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .insert(name.to_owned(), t);
        Ok(())
    }

    /// Launcher: the first remote service that is not connected on its host
    /// yet, and what is missing of it.
    pub fn missing(&self) -> Option<(String, String)> {
        let LinkSide::Launcher(plan) = &self.side else {
            return None;
        };
        let st = lock(&self.status);
        plan.services(graph::Placement::Remote).find_map(|s| {
            let what = if !st.served.contains(s) {
                format!(
                    "no `anticipate serve {s} --namespace {}` has connected to this launcher yet",
                    self.ns
                )
            } else if !st.ready.contains(s) {
                "its host has not connected it yet (see that host's logs)".to_owned()
            } else {
                return None;
            };
            Some((s.to_owned(), what))
        })
    }

    /// What ended the link, if something did: on the launcher, a remote
    /// service gone (its serve process, or the link, ended) or a sample of
    /// another build; elsewhere, the launcher gone.
    pub fn gone(&self) -> Option<String> {
        let st = lock(&self.status);
        if let Some(e) = st.fatal.as_ref() {
            return Some(e.clone());
        }
        match &self.side {
            LinkSide::Launcher(_) => st.gone.as_ref().map(|s| {
                let how = st
                    .reasons
                    .get(s)
                    .map_or("its serve process or the link to it ended", String::as_str);
                format!("{s} (remote) is gone: {how}")
            }),
            _ => st
                .launcher_gone
                .then(|| "the launcher's end of the link is gone".to_owned()),
        }
    }

    /// Launcher: tells the other side the pipeline has started.
    pub fn started(&self) {
        let _ = self
            .session
            .put(key(&self.ns, "meta/start"), Vec::new())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            .wait();
    }

    /// Serve: says that `service` is connected on this host.
    pub fn ready(&self, service: &str) -> Result<(), Failure> {
        self.token(&format!("meta/ready/{service}"))
    }

    /// Serve: says how `service` ended, and withdraws it.
    pub fn ended(&self, service: &str, how: &str) {
        let _ = self
            .session
            .put(
                key(&self.ns, &format!("meta/exit/{service}")),
                how.to_owned(),
            )
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            .wait();
        let mut tokens = self
            .tokens
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        tokens.remove(&format!("meta/ready/{service}"));
        tokens.remove(&format!("meta/serve/{service}"));
    }

    /// Whether the last tick of `topic` went out over the link.
    pub fn sent_last_tick(&self, topic: &str) -> bool {
        lock(&self.status).last_ticks.contains(topic)
    }

    /// Samples from the link that did not enter the domain, per reason.
    pub fn refused(&self) -> BTreeMap<String, u64> {
        lock(&self.status)
            .refused
            .iter()
            .map(|(k, n)| ((*k).to_owned(), *n))
            .collect()
    }

    /// What went each way and what was lost on the way here.
    pub fn carried(&self) -> LinkCounts {
        lock(&self.status).counts
    }

    /// The bridge's end line: what went each way, what was lost on the
    /// way here and what was refused.
    pub fn end_line(&self) -> String {
        let LinkCounts {
            sent,
            failed,
            dropped,
            tools_dropped,
            received,
            lost,
        } = self.carried();
        let refused = self.refused();
        let tools = match tools_dropped {
            0 => String::new(),
            n => format!(
                "; {n} tools' copies not sent, by design: they go only while the link has room"
            ),
        };
        let mut line = format!(
            "{sent} samples sent ({failed} failed, {dropped} dropped: the link was behind{tools}), {received} received ({lost} lost on the way)"
        );
        if !refused.is_empty() {
            let per: Vec<String> = refused.iter().map(|(k, n)| format!("{n} {k}")).collect();
            line.push_str(&format!(", refused: {}", per.join(", ")));
        }
        line
    }

    /// Stops the threads (waiting a second at most for each: one may be
    /// held by a reader that is gone) and closes the session.
    pub fn close(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for (h, done) in self.threads.drain(..) {
            if done.recv_timeout(Duration::from_secs(1)).is_ok() {
                let _ = h.join();
            }
        }
        self.tokens
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clear();
        self.keep.clear();
        let _ = self.session.close().wait();
    }
}
