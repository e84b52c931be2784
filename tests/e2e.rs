//! The end-to-end tests, one test binary: each file of tests/ is a module
//! of it (`cargo test --workspace --test e2e <module>::` runs one file, e.g.
//! `--test e2e camera::`). One binary instead of one a file: its tests run
//! side by side across files (three at a time: .cargo/config.toml), not
//! file after file with one core idle at each file's slowest test, and it
//! is linked once (BENCHMARKS.md, "Builds and tests").

mod bad_input;
mod bridge;
mod build_script;
mod camera;
mod cli;
mod disk_full;
mod domains;
mod external;
mod faults;
mod first_build;
mod install;
mod interop;
mod layout;
mod link_trust;
mod lost_ball;
mod misses;
mod netns;
mod pipeline;
mod realtime;
mod replay;
mod restart;
mod ros2;
mod ros2_live;
mod systemd;
mod tools;
mod trust;
mod view;
