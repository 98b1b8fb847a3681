//! The instruction set the vector kernels run on: detected once per process, capped by one
//! environment variable, `SM_ISA` (`portable`, `avx2` or `avx512`).
//!
//! Every kernel gives the same numbers on every level (no fused multiply-adds where a scalar
//! twin exists); a level only changes how many lanes an instruction handles. The cap is for
//! comparing levels on one machine; a value that names no level is reported once and ignored.

use std::sync::OnceLock;

/// A level of vector instructions, from the least to the most capable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Isa {
    /// Plain Rust; the compiler vectorises what it can for the build's target.
    Portable,
    /// AVX2 with FMA (x86-64).
    Avx2,
    /// AVX-512F on top of AVX2 (x86-64).
    Avx512,
}

impl Isa {
    /// Its name as `SM_ISA` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    fn parse(text: &str) -> Option<Isa> {
        [Isa::Portable, Isa::Avx2, Isa::Avx512].into_iter().find(|isa| isa.name() == text.trim())
    }
}

/// The most capable level this processor runs, whatever `SM_ISA` says.
pub fn detected() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        let avx2 = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
        if avx2 && std::is_x86_feature_detected!("avx512f") {
            return Isa::Avx512;
        }
        if avx2 {
            return Isa::Avx2;
        }
    }
    Isa::Portable
}

/// The level the kernels use: [`detected`], capped by `SM_ISA` when it is set.
pub fn isa() -> Isa {
    static CHOSEN: OnceLock<Isa> = OnceLock::new();
    *CHOSEN.get_or_init(|| {
        let found = detected();
        match std::env::var("SM_ISA") {
            Ok(text) => match Isa::parse(&text) {
                Some(cap) => found.min(cap),
                None => {
                    eprintln!("SM_ISA={text:?} names no level (portable, avx2, avx512): ignored");
                    found
                }
            },
            Err(_) => found,
        }
    })
}

/// Every level this processor runs, the least first (for tests that compare the levels).
pub fn available() -> Vec<Isa> {
    [Isa::Portable, Isa::Avx2, Isa::Avx512].into_iter().filter(|&level| level <= detected()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_nothing_else_does() {
        for level in [Isa::Portable, Isa::Avx2, Isa::Avx512] {
            assert_eq!(Isa::parse(level.name()), Some(level));
        }
        assert_eq!(Isa::parse("sse2"), None);
        assert_eq!(Isa::parse(""), None);
    }

    #[test]
    fn the_chosen_level_runs_here() {
        assert!(isa() <= detected());
        assert_eq!(available().first(), Some(&Isa::Portable));
        assert_eq!(available().last(), Some(&detected()));
    }
}
