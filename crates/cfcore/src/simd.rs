//! Which SIMD paths run. Every wide kernel computes what its scalar reference computes, to the
//! bit (no reordered or fused float operations), so the choice changes speed only. It is made
//! at run time (the wheel targets plain x86-64); tests turn the wide paths off on their own
//! thread to compare the two.

#[cfg(test)]
use std::cell::Cell;

#[cfg(test)]
thread_local! {
    static SCALAR_ONLY: Cell<bool> = const { Cell::new(false) };
}

/// Whether the AVX2 kernels may run: the CPU has AVX2, unless a test has turned them off on
/// this thread (`scalar_only`).
pub(crate) fn avx2() -> bool {
    #[cfg(test)]
    if SCALAR_ONLY.with(Cell::get) {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `f` run on the scalar paths only (this thread), the reference the wide paths are
/// compared with.
#[cfg(test)]
pub(crate) fn scalar_only<T>(f: impl FnOnce() -> T) -> T {
    struct Restore;
    impl Drop for Restore {
        fn drop(&mut self) {
            SCALAR_ONLY.with(|c| c.set(false));
        }
    }
    SCALAR_ONLY.with(|c| c.set(true));
    let _restore = Restore;
    f()
}

/// For a test comparing the two paths: whether there is a wide one to compare here (says so
/// when there is not, so that a pass on such a machine is not read as a comparison).
#[cfg(test)]
pub(crate) fn wide_to_compare() -> bool {
    let here = avx2();
    if !here {
        eprintln!("no AVX2 on this machine: the wide path is not compared");
    }
    here
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_only_turns_the_wide_paths_off_and_back_on() {
        let before = avx2();
        assert!(!scalar_only(avx2));
        assert_eq!(avx2(), before);
    }
}
