//! Which build a binary is: the cargo profile it was made with. `release`
//! (what the measurement scripts and `deploy/install.sh` build: everything
//! optimised), `launch` (deploy/launch.sh's first build: our crates at
//! opt-level 1, most dependencies at 0: Cargo.toml) or `dev` (`cargo build`,
//! the tests).
//! A figure measured of a pipeline says which (`latency`, `topics`,
//! summary.json): only `release`'s are the project's figures.
//!
//! Every binary says it after its version (`--version`), so that a tool can
//! read it from the file of a running process (`/proc/PID/exe`) without
//! asking the process.

/// The cargo profile of this build.
pub const PROFILE: &str = env!("ANTICIPATE_CARGO_PROFILE");

/// The version as every binary prints it: `0.1.0 (cargo profile launch)`.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (cargo profile ",
    env!("ANTICIPATE_CARGO_PROFILE"),
    ")"
);

/// Whether `profile` is one whose figures are the project's.
pub fn is_release(profile: &str) -> bool {
    profile == "release"
}

/// The profile a binary file says it was built with (its `VERSION`), if
/// it says one: `bytes` is the file. Not the needle whole in this file's
/// code, so that a binary holding this function is not taken for a build
/// called by whatever follows it.
pub fn profile_in(bytes: &[u8]) -> Option<&str> {
    let needle = [b" (cargo ".as_slice(), b"profile "].concat();
    let mut rest = bytes;
    while let Some(at) = rest
        .windows(needle.len())
        .position(|w| w == needle.as_slice())
    {
        let after = &rest[at + needle.len()..];
        let name = after
            .iter()
            .take(33)
            .position(|b| *b == b')')
            .map(|n| &after[..n])
            .filter(|n| !n.is_empty())
            .filter(|n| {
                n.iter()
                    .all(|b| b.is_ascii_alphanumeric() || *b == b'-' || *b == b'_')
            });
        if let Some(n) = name {
            return std::str::from_utf8(n).ok();
        }
        rest = after;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Contract: the profile is read back from bytes holding the version
    /// as a binary holds it, and nothing else is taken for one.
    #[test]
    fn the_profile_is_found_in_a_binary_and_nothing_else_is() {
        let file = [
            b"\x00junk (cargo profile \x00".as_slice(),
            VERSION.as_bytes(),
            b"\x00",
        ]
        .concat();
        assert_eq!(profile_in(&file), Some(PROFILE));
        assert_eq!(profile_in(b"0.1.0 (cargo profile launch)"), Some("launch"));
        assert_eq!(profile_in(b"(cargo profile )"), None);
        assert_eq!(profile_in(b"(cargo profile a b)"), None);
        assert_eq!(profile_in(b"nothing"), None);
        assert!(["dev", "release", "launch"].contains(&PROFILE), "{PROFILE}");
    }
}
