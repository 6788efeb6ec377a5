//! Every registered agent kind, learned or not, passes the agent contract
//! (batched and alone, twice, bit for bit), built through the one registry
//! in check mode: a cached checkpoint loads, a missing one gives untrained
//! weights (the contract does not depend on training).

use harness_core::contract::check_agent;
use harness_learn::registry::{BuildContext, BuildMode, build_agent, kinds};

#[test]
fn every_registered_kind_passes_the_contract() {
    let scenes: Vec<harness_core::Scene> = (0..3)
        .map(|k| harness_scenarios::generate_scene(&Default::default(), 3, k))
        .collect();
    let ctx = BuildContext::standalone(BuildMode::Check);
    let all = kinds();
    for kind in ["expert", "idm", "bc_highest", "bc_sample", "cimrl", "sac"] {
        assert!(all.iter().any(|k| k.kind == kind), "{kind} is not registered");
    }
    for kind in all {
        let agent = build_agent(kind.kind, kind.kind, &serde_json::Value::Null, &ctx)
            .unwrap_or_else(|e| panic!("{}: {e}", kind.kind));
        check_agent(agent.as_ref(), &scenes).unwrap_or_else(|e| panic!("{}: {e:?}", kind.kind));
    }
}
