//! summary.json's fields that a run without ground truth leaves out: the
//! defaults they read back as, and the tests that leave them out.

pub(super) fn yes() -> bool {
    true
}
pub(super) fn is_true(b: &bool) -> bool {
    *b
}
pub(super) fn is_zero(n: &u64) -> bool {
    *n == 0
}
pub(super) fn nan() -> f64 {
    f64::NAN
}
pub(super) fn nan2() -> [f64; 2] {
    [f64::NAN; 2]
}
pub(super) fn f64_nan(v: &f64) -> bool {
    v.is_nan()
}
pub(super) fn any_nan(v: &[f64; 2]) -> bool {
    v.iter().any(|x| x.is_nan())
}
