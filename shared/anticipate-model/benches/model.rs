#![allow(missing_docs)] // criterion_group! generates an undocumented function.
//! ns per tick of each pure stage and of the whole in-process loop
//! (`cargo bench -p anticipate-model --bench model`).

use anticipate_model::Scenario;
use anticipate_model::reference::ReferenceLoop;
use anticipate_model::{
    AdaptiveResponse, AnticipatingResponse, Control, DelayedPerception, Params, PdController,
    Percept, Ramp, State, World,
};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn stages(c: &mut Criterion) {
    let s = Scenario::paper();
    let mut g = c.benchmark_group("stage");
    g.bench_function("world.step", |b| {
        let mut w = World::new(s.dt(), s.segments());
        b.iter(|| w.step(black_box(&Control::new(0.1, 0.2, 0.0, 0.0))))
    });
    g.bench_function("perception.record+percept", |b| {
        let mut p = DelayedPerception::new(65, 0.0, 1);
        let mut k = 0u64;
        b.iter(|| {
            p.record_state(k, State::repeat(1.0));
            p.record_control(k, Control::zeros());
            k += 1;
            black_box(p.percept(k - 1))
        })
    });
    g.bench_function("adaptive.step", |b| {
        let mut a = AdaptiveResponse::new(Ramp, s.dt(), 1.0);
        let p = Percept {
            x_tau: State::new(0.1, 0.2, 0.3, 0.4),
            u_tau: Control::zeros(),
        };
        b.iter(|| black_box(a.step(black_box(&p))))
    });
    g.bench_function("anticipating.step+controller", |b| {
        let mut r = AnticipatingResponse::new(Ramp, s.dt(), 1.0, 65);
        let pd = PdController { kp: 1.0, kd: 2.0 };
        let alpha = Params::new(-2.0, -0.5);
        b.iter(|| {
            let u = pd.control(&r.y(), &alpha);
            r.step(black_box(&State::new(0.1, 0.2, 0.3, 0.4)), &alpha, &u);
        })
    });
    g.bench_function("detector.step", |b| {
        let mut d = anticipate_model::detect::EventDetector::new(1000, 3.0);
        let mut x = 0.5f64;
        b.iter(|| {
            x = (x * 3.7 * (1.0 - x)).clamp(1e-9, 1.0 - 1e-9);
            black_box(d.step(black_box(x)))
        })
    });
    // Every method of `[detector] method`, on the same chaotic stand-in for V.
    for method in anticipate_model::detect::Method::ALL {
        g.bench_function(format!("detectors.{}.step", method.name()), |b| {
            let mut d =
                anticipate_model::detect::Detector::new(anticipate_model::detect::DetectorParams {
                    method,
                    window: 1000,
                    threshold: 3.0,
                    false_alarms_per_hour: 1.0,
                    refractory_ticks: 100,
                    rate_hz: 100.0,
                    hold: 400,
                    v_min: 0.0,
                });
            let mut x = 0.5f64;
            b.iter(|| {
                x = (x * 3.7 * (1.0 - x)).clamp(1e-9, 1.0 - 1e-9);
                black_box(d.step(black_box(x)))
            })
        });
    }
    g.finish();
}

fn whole_loop(c: &mut Criterion) {
    let s = Scenario::paper();
    c.bench_function("reference loop, per tick", |b| {
        let mut lp = ReferenceLoop::new(&s);
        b.iter(|| black_box(lp.step()))
    });
    c.bench_function("reference run, 10000 ticks", |b| {
        b.iter(|| black_box(anticipate_model::reference::simulate(&s)))
    });
    c.bench_function("trace.csv of 10000 ticks", |b| {
        let rows = anticipate_model::reference::simulate(&s);
        let mut buf = Vec::with_capacity(6 << 20);
        b.iter(|| {
            buf.clear();
            anticipate_model::output::write_trace(&mut buf, black_box(&rows))
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default();
    targets = stages, whole_loop
}
criterion_main!(benches);
