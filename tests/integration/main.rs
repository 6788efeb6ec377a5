//! One integration-test binary (ripgrep's habit), with one module per
//! contract: thread-count determinism, the quick suite's report snapshot,
//! suite errors, closed-loop behaviour on hand-built scenes, Waymax parity.

mod bounded_inputs;
mod composition;
mod determinism;
mod quick_rl;
mod quick_suite;
mod real_logs;
mod sharding;
mod sim_closed_loop;
mod suite_errors;
mod waymax_parity;
