//! Constant velocity: the ego keeps its current speed and heading. The
//! simplest open-loop baseline; it ignores the map and other objects, so it
//! collides and leaves curved roads, which is what makes it a useful floor.

use harness_core::{Action, Agent, AgentError, BicycleAction, Decision};

pub struct ConstantVelocityAgent {
    name: String,
}

impl ConstantVelocityAgent {
    pub fn new(name: &str) -> Self {
        Self { name: name.to_string() }
    }
}

impl Agent for ConstantVelocityAgent {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        Ok(batch
            .iter()
            .map(|_| Action::Bicycle(BicycleAction::new(0.0, 0.0)))
            .collect())
    }
}
