//! The parts of a set-up file the emulator reads.
//!
//! The file is the gateway's (`config/*.toml`); its full schema, with
//! `deny_unknown_fields` at every level, lives in `gateway::config`. The emulator
//! reads only its own sections here (each strict) and leaves the rest to the gateway.

use crate::faults::FaultSpec;
use crate::plant::PlantConfig;
use arm::ArmParams;
use drivers::units::JointUnits;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `[sim]`: how the emulator behaves beyond the physics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSection {
    /// Seed of the fault generator.
    pub seed: u64,
    /// Quick stop with EMCY 0x8250 after this many SYNCs without an RPDO.
    pub rpdo_timeout_syncs: u32,
    /// Quick stop with EMCY 0x8250 after this many ms of wall clock without an RPDO,
    /// also when SYNCs stop (the master died).
    #[serde(default = "default_rpdo_timeout_ms")]
    pub rpdo_timeout_ms: u64,
}

fn default_rpdo_timeout_ms() -> u64 {
    500
}

impl Default for SimSection {
    fn default() -> Self {
        SimSection { seed: 1, rpdo_timeout_syncs: 10, rpdo_timeout_ms: default_rpdo_timeout_ms() }
    }
}

/// What `sim_drive` needs from a set-up file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct SimSetup {
    /// Control (SYNC) period, s.
    pub period: f64,
    /// The arm.
    pub arm: ArmParams,
    /// The plant's truth.
    pub plant: PlantConfig,
    /// The two drives.
    pub drives: Vec<JointUnits>,
    /// Faults to inject.
    #[serde(default)]
    pub faults: Vec<FaultSpec>,
    /// Emulator settings.
    #[serde(default)]
    pub sim: SimSection,
}

impl SimSetup {
    /// Read and parse `path`; errors name the file and line.
    pub fn load(path: &Path) -> Result<SimSetup, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        SimSetup::parse(&text, &path.display().to_string())
    }

    /// Parse TOML text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<SimSetup, String> {
        let s: SimSetup = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|r| text[..r.start.min(text.len())].matches('\n').count() + 1);
            format!("{origin}:{}: {}", line.unwrap_or(0), e.message().trim())
        })?;
        if s.drives.len() != 2 {
            return Err(format!("{origin}: drives: the emulator has two drives, the file lists {}", s.drives.len()));
        }
        for (i, d) in s.drives.iter().enumerate() {
            if let Some((field, why)) = d.problems().into_iter().next() {
                return Err(format!("{origin}: drives[{i}].{field}: {why}"));
            }
        }
        if s.drives[0].node == s.drives[1].node {
            return Err(format!("{origin}: drives: both drives have node id {}", s.drives[0].node));
        }
        for f in &s.faults {
            f.check().map_err(|e| format!("{origin}: faults: {e}"))?;
        }
        Ok(s)
    }
}
