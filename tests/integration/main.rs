//! One integration-test binary (ripgrep's habit), with one module per
//! contract: bounded inputs (oversized or endless files fail fast), suite
//! composition (include, mix, mined, sweeps), thread-count determinism,
//! the RL regression gate, the quick suite's report snapshot, real logs,
//! sharded runs and their merge, closed-loop behaviour on hand-built
//! scenes, suite errors, Waymax parity.

mod bounded_inputs;
mod composition;
mod determinism;
mod quick_rl;
mod quick_suite;
mod real_logs;
mod replicates;
mod sharding;
mod sim_closed_loop;
mod suite_errors;
mod waymax_parity;
