//! The paper's four ways of acting on delayed observations. One type,
//! used by scenario files, the command line, checkpoints and the TUI.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Strategy {
    /// The actor reads the latent at the delivered observation and the
    /// pending actions; imagination runs H + d steps.
    Extended,
    /// The actor reads only the latent at the delivered observation.
    Memoryless,
    /// Rolls the world model's prior d steps forward with the pending
    /// actions, then acts with the ordinary actor (training and acting).
    Latent,
    /// An agent trained without delay, acting through Latent's rollout.
    Agnostic,
}

impl Strategy {
    pub const ALL: [Strategy; 4] = [
        Strategy::Extended,
        Strategy::Memoryless,
        Strategy::Latent,
        Strategy::Agnostic,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Strategy::Extended => "extended",
            Strategy::Memoryless => "memoryless",
            Strategy::Latent => "latent",
            Strategy::Agnostic => "agnostic",
        }
    }
}

impl fmt::Display for Strategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, thiserror::Error)]
#[error("unknown strategy `{0}`; expected one of extended, memoryless, latent, agnostic")]
pub struct UnknownStrategy(pub String);

impl FromStr for Strategy {
    type Err = UnknownStrategy;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Strategy::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| UnknownStrategy(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for s in Strategy::ALL {
            assert_eq!(s.name().parse::<Strategy>().unwrap(), s);
            assert_eq!(s.to_string().to_uppercase().parse::<Strategy>().unwrap(), s);
        }
        assert!("lattent".parse::<Strategy>().is_err());
    }
}
