//! What the config says about MIT-mode drives: the `[protocol.mit]` table and
//! each drive's `[[drives]]` table.

use super::packing::ModelRanges;
use crate::time::Duration;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The reply the drives send.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplyFormat {
    /// 8 bytes: the mini-cheetah's six, then temperature (raw − 40 °C) and an
    /// error code (CubeMars AK series).
    #[default]
    Cubemars,
    /// 6 bytes: id, position, velocity, torque (Ben Katz's mini-cheetah firmware).
    MiniCheetah,
}

impl ReplyFormat {
    /// Data bytes of a reply.
    pub const fn bytes(self) -> usize {
        match self {
            ReplyFormat::Cubemars => 8,
            ReplyFormat::MiniCheetah => 6,
        }
    }
}

/// What goes on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Wire {
    /// MIT mode proper: 16/12-bit packed commands and replies.
    #[default]
    Packed,
    /// Simulation only, never on a real drive: f64 torques and f64 replies (see
    /// [`super::packing::exact`]), to measure what the packing costs the controller.
    Exact,
}

/// The `[protocol.mit]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MitSettings {
    /// The id the drives reply to (the CubeMars default is 0).
    #[serde(default)]
    pub master_id: u8,
    /// The ranges of each drive model, by the name `[[drives]] model` uses. Left
    /// out, the CubeMars table of protocols.md; written, it replaces that table
    /// whole.
    #[serde(default = "builtin_models")]
    pub models: BTreeMap<String, ModelRanges>,
    /// The drives' reply: "cubemars" (8 bytes) or "mini_cheetah" (6).
    #[serde(default)]
    pub reply: ReplyFormat,
    /// "packed" (MIT mode) or "exact" (simulation only).
    #[serde(default)]
    pub wire: Wire,
    /// Time every drive has to answer the boot probe, ms.
    #[serde(default = "defaults::boot_timeout_ms")]
    pub boot_timeout_ms: u64,
    /// How often the boot probe (exit motor mode) goes to a drive that has not
    /// answered yet, ms.
    #[serde(default = "defaults::probe_interval_ms")]
    pub probe_interval_ms: u64,
    /// Time every drive has to answer exit motor mode in the safe stop, ms.
    #[serde(default = "defaults::stop_timeout_ms")]
    pub stop_timeout_ms: u64,
    /// What the drives' firmware CAN timeout is set to, ms, as the user declares
    /// it: 0 = none (the factory default), and a drive then keeps applying its last
    /// command if the gateway dies. The gateway can neither set nor read it over
    /// this protocol (the vendor's tool sets it); it is here to be reported and
    /// checked against the period.
    #[serde(default)]
    pub drive_can_timeout_ms: u32,
}

/// The CubeMars models of protocols.md.
pub fn builtin_models() -> BTreeMap<String, ModelRanges> {
    ModelRanges::CUBEMARS.iter().filter_map(|m| Some((m.to_string(), ModelRanges::cubemars(m)?))).collect()
}

mod defaults {
    pub fn boot_timeout_ms() -> u64 {
        1000
    }
    pub fn probe_interval_ms() -> u64 {
        20
    }
    pub fn stop_timeout_ms() -> u64 {
        50
    }
}

impl Default for MitSettings {
    fn default() -> MitSettings {
        MitSettings {
            master_id: 0,
            models: builtin_models(),
            reply: ReplyFormat::default(),
            wire: Wire::default(),
            boot_timeout_ms: defaults::boot_timeout_ms(),
            probe_interval_ms: defaults::probe_interval_ms(),
            stop_timeout_ms: defaults::stop_timeout_ms(),
            drive_can_timeout_ms: 0,
        }
    }
}

/// Periods the safe stop needs at least: a zero command, exit motor mode, its reply.
const STOP_PERIODS: u64 = 3;

impl MitSettings {
    /// Every setting that cannot work with control period `period`, by its path.
    pub fn problems(&self, period: Duration) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let path = |f: &str| format!("protocol.mit.{f}");
        if self.models.is_empty() {
            out.push((path("models"), "no drive models: every drive needs its model's ranges".into()));
        }
        for (name, r) in &self.models {
            for (field, why) in r.problems() {
                out.push((path(&format!("models.{name}.{field}")), why));
            }
        }
        if self.probe_interval_ms == 0 {
            out.push((path("probe_interval_ms"), "must be positive".into()));
        }
        if self.boot_timeout_ms < self.probe_interval_ms {
            out.push((
                path("boot_timeout_ms"),
                format!(
                    "{} ms is shorter than one probe interval ({} ms)",
                    self.boot_timeout_ms, self.probe_interval_ms
                ),
            ));
        }
        let stop = Duration::from_millis(self.stop_timeout_ms);
        if stop < period.saturating_mul(STOP_PERIODS) {
            out.push((
                path("stop_timeout_ms"),
                format!(
                    "{} ms is under {STOP_PERIODS} periods ({:?}): a zero command, exit motor mode and its reply",
                    self.stop_timeout_ms,
                    period.saturating_mul(STOP_PERIODS)
                ),
            ));
        }
        let can = Duration::from_millis(self.drive_can_timeout_ms as u64);
        if self.drive_can_timeout_ms > 0 && can < period.saturating_mul(2) {
            out.push((
                path("drive_can_timeout_ms"),
                format!(
                    "{} ms is under two periods ({:?}): the drives would leave motor mode between commands",
                    self.drive_can_timeout_ms,
                    period.saturating_mul(2)
                ),
            ));
        }
        out
    }
}

/// One `[[drives]]` table of an MIT-mode drive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MitDrive {
    /// The drive's CAN id (1..=127, not the master id): its commands go there.
    pub node: u8,
    /// The drive's model: a key of `[protocol.mit.models]`.
    pub model: String,
    /// +1 when the motor turns with the joint, −1 against: q = direction·(p −
    /// zero_offset), torque sent = direction·τ.
    pub direction: i8,
    /// The motor position at joint angle 0, rad.
    #[serde(default)]
    pub zero_offset_rad: f64,
}

impl MitDrive {
    /// Every field that cannot work with `settings`, by name.
    pub fn problems(&self, settings: &MitSettings) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        if !(1..=127).contains(&self.node) {
            out.push(("node", format!("drive ids are 1..=127, got {}", self.node)));
        } else if self.node == settings.master_id {
            out.push(("node", format!("{} is the master id (protocol.mit.master_id): replies go there", self.node)));
        }
        match settings.models.get(&self.model) {
            None => {
                let known: Vec<&str> = settings.models.keys().map(String::as_str).collect();
                out.push(("model", format!("{:?} is not in protocol.mit.models ({})", self.model, known.join(", "))));
            }
            Some(r) => {
                let [lo, hi] = r.p;
                if !(lo..=hi).contains(&self.zero_offset_rad) {
                    out.push((
                        "zero_offset_rad",
                        format!("{} rad is outside the model's position range [{lo}, {hi}]", self.zero_offset_rad),
                    ));
                }
            }
        }
        if self.direction != 1 && self.direction != -1 {
            out.push(("direction", format!("must be 1 or -1, got {}", self.direction)));
        }
        if !self.zero_offset_rad.is_finite() {
            out.push(("zero_offset_rad", "must be finite".into()));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive() -> MitDrive {
        MitDrive { node: 1, model: "AK80-9".into(), direction: 1, zero_offset_rad: 0.0 }
    }

    #[test]
    fn defaults_and_names() {
        let s: MitSettings = serde_json::from_str("{}").unwrap();
        assert_eq!(s, MitSettings::default());
        assert_eq!((s.master_id, s.reply, s.wire), (0, ReplyFormat::Cubemars, Wire::Packed));
        assert_eq!(
            (s.boot_timeout_ms, s.probe_interval_ms, s.stop_timeout_ms, s.drive_can_timeout_ms),
            (1000, 20, 50, 0)
        );
        assert_eq!(s.models.len(), 6);
        let s: MitSettings = serde_json::from_str(r#"{"reply": "mini_cheetah", "wire": "exact"}"#).unwrap();
        assert_eq!((s.reply, s.wire), (ReplyFormat::MiniCheetah, Wire::Exact));
        assert!(serde_json::from_str::<MitSettings>(r#"{"replies": "cubemars"}"#).is_err());
        let again: MitSettings = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(again, s);
        assert!(serde_json::from_str::<MitDrive>(r#"{"node": 1, "model": "X", "direction": 1, "gear": 9}"#).is_err());
        let d: MitDrive = serde_json::from_str(r#"{"node": 1, "model": "AK80-9", "direction": -1}"#).unwrap();
        assert_eq!(d.zero_offset_rad, 0.0);
    }

    #[test]
    fn settings_problems_name_the_path() {
        let period = Duration::from_millis(1);
        assert!(MitSettings::default().problems(period).is_empty());
        let mut s = MitSettings::default();
        s.models.get_mut("AK80-9").unwrap().t = [18.0, -18.0];
        s.stop_timeout_ms = 2;
        s.drive_can_timeout_ms = 1;
        s.probe_interval_ms = 0;
        let paths: Vec<String> = s.problems(period).into_iter().map(|p| p.0).collect();
        assert_eq!(
            paths,
            [
                "protocol.mit.models.AK80-9.t",
                "protocol.mit.probe_interval_ms",
                "protocol.mit.stop_timeout_ms",
                "protocol.mit.drive_can_timeout_ms"
            ]
        );
        let none = MitSettings { models: BTreeMap::new(), ..MitSettings::default() };
        assert_eq!(none.problems(period)[0].0, "protocol.mit.models");
    }

    #[test]
    fn drive_problems_name_the_field() {
        let s = MitSettings::default();
        assert!(drive().problems(&s).is_empty());
        let bad = MitDrive { node: 0, model: "AK99".into(), direction: 0, zero_offset_rad: f64::NAN };
        let fields: Vec<&str> = bad.problems(&s).into_iter().map(|p| p.0).collect();
        assert_eq!(fields, ["node", "model", "direction", "zero_offset_rad"]);
        let on_master = MitDrive { node: 5, ..drive() };
        assert_eq!(on_master.problems(&MitSettings { master_id: 5, ..s.clone() })[0].0, "node");
        let far = MitDrive { zero_offset_rad: 13.0, ..drive() };
        assert_eq!(far.problems(&s)[0].0, "zero_offset_rad");
    }
}
