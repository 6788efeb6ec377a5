//! Reinforcement learning inside harness: the simulator as an environment
//! at decision granularity (`env`), the trainers' scenes (`scenes`:
//! procedural or recorded), the shared state encoder and training
//! utilities (`nn`), the candidate sets and their features (`candidates`),
//! CIMRL's equations as plain arithmetic (`targets`), and the CIMRL
//! network, trainer and agent (`cimrl`) with the episode shard files its
//! distributed collection exchanges (`episodes_io`), and the continuous SAC
//! baseline (`sac`). Everything trains on the Flex
//! CPU backend with seeded initialisation, fixed work chunks and ordered
//! reductions, so a training run is reproducible byte for byte.

pub mod candidates;
pub mod cimrl;
pub mod env;
pub mod episodes_io;
pub mod nn;
pub mod route_features;
pub mod sac;
pub mod scenes;
pub mod targets;
