//! `--restart`: noticing a crashed service, respawning it from its
//! checkpoint, the reconnect handshake with the other stages, and the
//! records the summary keeps.

use super::children::{Service, Spawner, check_children, describe, failed_child_but};
use super::{fail1, tracing_line};
use anticipate_contract::failure::Failure;
use anticipate_contract::graph::{self, Pipeline};
use anticipate_ipc::collector::Collector;
use anticipate_ipc::ipc::{self, Ipc};
use anticipate_ipc::stage;
use anticipate_model::output;
use anyhow::anyhow;
use std::time::{Duration, Instant};

/// What `--restart` needs while the run goes on.
pub(super) struct Supervisor<'a> {
    pub(super) spawner: &'a Spawner,
    /// The launcher's listener on `stage::RECONNECTED` (with --restart).
    pub(super) acks: Option<&'a ipc::SignalInbox>,
    pub(super) max_restarts: u32,
}

/// Longest a restart may take, from the crash to the restarted service going on.
pub(super) const RESTART_TIMEOUT: Duration = Duration::from_secs(10);

/// How often the launcher asks whether a service has ended (a `waitpid` per
/// service) while no restart is under way: a lock-step run wakes the
/// launcher thousands of times a second, a crash need not be noticed faster.
pub(super) const CHILD_CHECK: Duration = Duration::from_millis(20);

/// Where a restart stands.
pub(super) enum Phase {
    /// Started again; waiting for it to say its ports are up.
    Spawned,
    /// `RECONNECT` fired; waiting for these readers (indices in `SERVICES`).
    Acks(Vec<usize>),
}

/// A restart in progress.
pub(super) struct Restarting {
    /// Index into the services.
    pub(super) index: usize,
    pub(super) phase: Phase,
    pub(super) noticed: Instant,
    /// How it ended, as the record says (kept to redo the restart).
    pub(super) how: String,
}

/// The restarts of one run: the one in progress and the records.
#[derive(Default)]
pub(super) struct Restarts {
    pub(super) current: Option<Restarting>,
    /// Services that failed and wait for their restart: (index, how it ended).
    pub(super) pending: Vec<(usize, String)>,
    pub(super) records: Vec<output::RestartRecord>,
    /// Records whose service's output has not come back yet: (record, since).
    pub(super) watching: Vec<(usize, Instant)>,
    /// When the services were last asked whether they ended (`CHILD_CHECK`).
    pub(super) checked: Option<Instant>,
}

/// What a step of a restart works with.
struct Scene<'s, 'a> {
    sup: &'s Supervisor<'a>,
    acks: &'s ipc::SignalInbox,
    node: &'s Ipc,
    inputs: &'s Collector,
}

/// A service next to `name` in the graph (it reads from it or writes to
/// it) that the launcher did not spawn.
fn external_neighbour(
    pipeline: Pipeline,
    name: &str,
    services: &[Service],
) -> Option<&'static str> {
    let row = graph::row(name)?;
    let writers = pipeline
        .reads(row)
        .filter_map(|r| pipeline.writer_of(r.topic));
    let mut near = writers.chain(pipeline.readers_of(name));
    near.find(|n| services.iter().any(|s| s.name == *n && s.child.is_none()))
}

impl Restarts {
    /// One step of supervision: notices a failed service, restarts it (with
    /// --restart) and drives the handshake. Returns why the run must end.
    pub(super) fn poll(
        &mut self,
        sup: &Supervisor<'_>,
        node: &Ipc,
        inputs: &Collector,
        services: &mut [Service],
    ) -> Result<Option<String>, Failure> {
        self.watch(inputs);
        if self.current.is_none() && self.checked.is_some_and(|t| t.elapsed() < CHILD_CHECK) {
            return Ok(None);
        }
        self.checked = Some(Instant::now());
        let Some(acks) = sup.acks else {
            return Ok(check_children(services));
        };
        let at = Scene {
            sup,
            acks,
            node,
            inputs,
        };
        if self.current.is_none() {
            return self.begin(&at, services);
        }
        self.advance(&at, services)
    }

    /// A service that failed: restarted from its checkpoint (the marker
    /// first, then its dead ports freed), unless its neighbour is external
    /// or it has been restarted too often (then: why the run ends).
    fn begin(
        &mut self,
        at: &Scene<'_, '_>,
        services: &mut [Service],
    ) -> Result<Option<String>, Failure> {
        self.notice_failures(services, None);
        // Upstream first (the services are in the graph's order): a stage
        // restarted while a service it reads is dead would wait for it.
        let Some(first) = (0..self.pending.len()).min_by_key(|&k| self.pending[k].0) else {
            return Ok(None);
        };
        let (i, how) = self.pending.remove(first);
        let name = services[i].name;
        if let Some(n) = external_neighbour(at.inputs.pipeline(), name, services) {
            return Ok(Some(format!(
                "{name} {how} and was not restarted: its neighbour {n} is external (an external process keeps no history to replay to a restarted stage)"
            )));
        }
        if services[i].restarts >= at.sup.max_restarts {
            return Ok(Some(format!(
                "{name} {how} (restarted {} times already)",
                services[i].restarts
            )));
        }
        let died_at_tick = at.inputs.output_of(name);
        // First the marker (publishers wait for a missing reader only
        // while it exists), then free the dead ports: a lock-step publisher may be blocked on
        // the dead reader's full buffer.
        if let Some(m) = at.sup.spawner.marker() {
            output::write_atomic(&m, name.as_bytes())
                .map_err(|e| fail1(anyhow!("cannot write {e}")))?;
        }
        at.node.cleanup_dead_nodes();
        let resumed_from_tick = at
            .sup
            .spawner
            .checkpoint(name)
            .and_then(|p| stage::checkpoint_tick(&p));
        tracing_line(&format!(
            "RESTART: {name} {how} at tick {}; restarting it from its checkpoint",
            died_at_tick.map_or_else(|| "-".to_owned(), |t| t.to_string())
        ));
        let _ = at.acks.fired_ids(); // stale answers of an earlier restart
        services[i].child = Some(at.sup.spawner.spawn(name, true).map_err(fail1)?);
        services[i].finished = false;
        services[i].restarts += 1;
        self.records.push(output::RestartRecord {
            service: name.to_owned(),
            cause: how.clone(),
            died_at_tick,
            resumed_from_tick,
            recovery_ms: None,
        });
        self.current = Some(Restarting {
            index: i,
            phase: Phase::Spawned,
            noticed: Instant::now(),
            how,
        });
        Ok(None)
    }

    /// The restart in progress: its ports up, then every live reader's
    /// acknowledgement, then resume (or why the run ends).
    fn advance(
        &mut self,
        at: &Scene<'_, '_>,
        services: &mut [Service],
    ) -> Result<Option<String>, Failure> {
        let Some(index) = self.current.as_ref().map(|r| r.index) else {
            return Ok(None);
        };
        // Before the restarted one's own end: a restarted reader whose
        // upstream died meanwhile finds its topic gone and exits.
        self.notice_failures(services, Some(index));
        if self.pending.iter().any(|(j, _)| *j < index) {
            self.redo_later(services);
            return Ok(None);
        }
        let Some(r) = &mut self.current else {
            return Ok(None);
        };
        let name = services[r.index].name;
        let child = services[r.index].child.as_mut();
        if let Some(Ok(Some(status))) = child.map(|c| c.try_wait()) {
            services[r.index].finished = true;
            return Ok(Some(format!(
                "{name} {} while being restarted",
                describe(status)
            )));
        }
        if r.noticed.elapsed() > RESTART_TIMEOUT {
            return Ok(Some(format!(
                "{name} was restarted but did not come back within {} s",
                RESTART_TIMEOUT.as_secs()
            )));
        }
        let ids = at.acks.fired_ids();
        match &mut r.phase {
            Phase::Spawned => {
                let me = graph::index_of(name).unwrap_or(0);
                if ids.contains(&me) {
                    // Its ports exist: every stage connects to them.
                    // Readers that have finished and left answer no more.
                    // Their answers carry their index in `SERVICES`; the
                    // run's own list holds only the run's services.
                    let readers = at
                        .inputs
                        .pipeline()
                        .readers_of(name)
                        .iter()
                        .filter_map(|n| {
                            let id = graph::index_of(n)?;
                            let s = services.iter_mut().find(|s| s.name == *n)?;
                            // An external reader does not take part (it is
                            // not ours; iceoryx2 connects it to the new ports).
                            let child = s.child.as_mut()?;
                            // (A failed one is reported when this restart is done.)
                            let exited = child.try_wait().ok().flatten();
                            if exited.is_some_and(|st| st.success()) {
                                s.finished = true;
                            }
                            exited.is_none().then_some(id)
                        })
                        .collect();
                    at.node.signal(stage::RECONNECT).map_err(fail1)?;
                    r.phase = Phase::Acks(readers);
                }
            }
            Phase::Acks(waiting) => waiting.retain(|w| !ids.contains(w)),
        }
        if matches!(&r.phase, Phase::Acks(w) if w.is_empty()) {
            at.inputs.connect().map_err(fail1)?;
            at.node.signal(stage::RESUME).map_err(fail1)?;
            if let Some(m) = at.sup.spawner.marker() {
                let _ = std::fs::remove_file(m);
            }
            self.watching.push((self.records.len() - 1, r.noticed));
            self.current = None;
        }
        Ok(None)
    }

    /// Every service (but `skip`) that failed since the last look joins the
    /// pending ones.
    fn notice_failures(&mut self, services: &mut [Service], skip: Option<usize>) {
        while let Some(failed) = failed_child_but(services, skip) {
            self.pending.push(failed);
        }
    }

    /// A service upstream of the one being restarted failed before the
    /// restart was done (two neighbours crashing at once, the downstream one
    /// noticed first): the restarted one has not resumed (it waits for the
    /// launcher's RESUME, or has exited on finding the dead one's topic
    /// gone), so it is stopped, its restart taken back, and both are
    /// restarted upstream first.
    fn redo_later(&mut self, services: &mut [Service]) {
        let Some(r) = self.current.take() else {
            return;
        };
        let upstream: Vec<&str> = self
            .pending
            .iter()
            .map(|(j, _)| services[*j].name)
            .collect();
        let upstream = upstream.join(", ");
        let s = &mut services[r.index];
        // Stopped but kept: a service without a child is an external one.
        if let Some(child) = s.child.as_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
        s.finished = true;
        s.restarts = s.restarts.saturating_sub(1);
        self.records.pop();
        tracing_line(&format!(
            "RESTART: {} failed before {} was back; restarting {upstream} first",
            upstream, s.name
        ));
        self.pending.push((r.index, r.how));
    }

    /// Whether a restart is in progress or waits (the collector then polls
    /// faster, and the run does not end while one does).
    pub(super) fn busy(&self) -> bool {
        self.current.is_some() || !self.pending.is_empty()
    }

    /// Notes the recovery of restarted services whose output is back.
    pub(super) fn watch(&mut self, inputs: &Collector) {
        let records = &mut self.records;
        self.watching.retain(|(i, since)| {
            let r = &mut records[*i];
            let newest = inputs.output_of(&r.service);
            let back = match (newest, r.died_at_tick) {
                (Some(n), Some(d)) => n > d,
                (Some(_), None) => true,
                (None, _) => false,
            };
            if back {
                r.recovery_ms = Some(since.elapsed().as_secs_f64() * 1e3);
            }
            !back
        });
    }
}
