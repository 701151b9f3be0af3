//! The steps more than one subcommand takes. Subcommands import from here and never from each
//! other; nothing here imports a subcommand.
//!
//! - [`flags`]: the command-line flags of several subcommands (roadmap overrides, cache folder).
//! - [`roadmap`]: the roadmap of a scenario, built with a progress bar or from the cache folder.
//! - [`reference`]: the reference of a scenario (planned, or regulation-only for the classical
//!   law), as `vservo eval` and `vservo demo` make it; the one regulation-only call.
//! - [`figures`]: a run's figures from its log (`vservo plot`, `demo`, `eval --out`).
//! - [`table`]: the human table of a run's summary (`vservo inspect`, `demo`).
//! - [`folder`]: a scenario's name as a folder name (`demo`, `eval --out`), never outside it.

pub mod figures;
pub mod flags;
pub mod folder;
pub mod reference;
pub mod roadmap;
pub mod table;
