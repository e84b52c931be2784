#![allow(missing_docs)] // criterion_group! generates an undocumented function.
//! µs per frame of the camera's rendering and tracking, at the sizes of
//! deploy/camera-bench.sh (`cargo bench -p anticipate-model --bench camera`).

use anticipate_model::camera::{self, Background, CameraConfig, Encoding, Tracker};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn cameras() -> [(&'static str, CameraConfig); 3] {
    let vga = CameraConfig::default();
    [
        ("vga mono8 plain noise 2", vga.clone()),
        (
            "vga mono8 texture noise 8",
            CameraConfig {
                background: Background::Texture,
                noise: 8.0,
                ..vga.clone()
            },
        ),
        (
            "1080p rgb8 plain noise 2",
            CameraConfig {
                width: 1920,
                height: 1080,
                encoding: Encoding::Rgb8,
                metres_per_pixel: 0.01,
                ..vga
            },
        ),
    ]
}

fn frames(c: &mut Criterion) {
    let mut g = c.benchmark_group("camera");
    for (name, cfg) in cameras() {
        let mut frame = vec![0u8; cfg.frame_bytes()];
        let renderer = camera::Renderer::new(&cfg);
        g.bench_function(format!("render, {name}"), |b| {
            let mut tick = 0u64;
            b.iter(|| {
                tick += 1;
                renderer.render([0.4, -0.2], [1.0, 2.0], tick, &mut frame);
                black_box(&frame);
            })
        });
        g.bench_function(format!("track, {name}"), |b| {
            renderer.render([0.4, -0.2], [1.0, 2.0], 7, &mut frame);
            let mut tracker = Tracker::new(&cfg, 0.01);
            b.iter(|| black_box(tracker.step(black_box(&frame))))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = frames
}
criterion_main!(benches);
