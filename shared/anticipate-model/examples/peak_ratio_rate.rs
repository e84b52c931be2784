//! The false-alarm rate of `peak-ratio` set to 1 per hour, on 20 h of
//! independent chi-square noise with 1, 2 and 4 components (V = 1/2 sum of
//! squared standard Gaussians): the figures quoted in its doc comment.
//!
//! `cargo run --release -p anticipate-model --example peak_ratio_rate`
use anticipate_model::detect::PeakRatioDetector;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
fn main() {
    for comps in [1usize, 2, 4] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(comps as u64);
        let mut d = PeakRatioDetector::new(400, 100.0, 1.0, 100);
        let th = d.threshold();
        let hours = 20.0;
        let (mut ev, mut above) = (0, 0);
        for _ in 0..(hours * 360000.0) as usize {
            let v: f64 = (0..comps)
                .map(|_| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    0.5 * z * z
                })
                .sum();
            let o = d.step(v);
            if o.event {
                ev += 1
            }
            if o.b > th {
                above += 1
            }
        }
        println!(
            "{comps} components: {:.2} events/h, {:.2} ticks above/h (set 1/h), r = {:.3}",
            ev as f64 / hours,
            above as f64 / hours,
            10f64.powf(th)
        );
    }
}
