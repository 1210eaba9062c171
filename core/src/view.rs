//! The arm's view, in Foxglove's own schemas: `/tf` (base → link1 → link2 → tip
//! from the logged angles) and `/scene` (the links, the desired contour, the
//! tip's trail, the field's arrows near the tip). Built on the logger side from
//! the `/control` records, by the MCAP sink and the live sink alike, so a
//! replayed log shows what the live view showed; the report draws its picture
//! of the scene from the same messages.

use crate::control::contour::{Contour, ContourConfig};
use crate::record::ControlRecord;
use crate::trial_clock::TrialStart;
use arm::{ArmParams, Vec2};
use live::arm_view::{self, colors, Links, Trail};
use live::foxglove::{FrameTransforms, SceneUpdate};

/// `/tf`'s topic.
pub const TF: &str = "/tf";
/// `/scene`'s topic.
pub const SCENE: &str = "/scene";

/// Seconds of the tip's path the trail shows, and its spacing: two turns of the
/// paper's circle at its steady speed, a point every 10 ms.
const TRAIL_SECONDS: f64 = 4.0;
const TRAIL_SPACING: f64 = 0.01;
/// Segments of the drawn contour.
const CONTOUR_SEGMENTS: usize = 240;
/// The field's arrows: a square grid of this many points a side, centred on the
/// tip, spaced a tenth of the contour's size.
const FIELD_GRID: i32 = 5;

/// What the scene is built from: the set-up's arm and contour, and the trail so far.
#[derive(Debug, Clone)]
pub struct ArmView {
    links: Links,
    contour: ContourConfig,
    outline: Vec<[f64; 2]>,
    spacing: f64,
    trail: Trail,
    start: TrialStart,
}

impl ArmView {
    /// The view of an arm and the contour it follows.
    pub fn of(arm: &ArmParams, contour: &ContourConfig) -> ArmView {
        let outline: Vec<[f64; 2]> = contour.get().polyline(CONTOUR_SEGMENTS).iter().map(|p| [p.x, p.y]).collect();
        let extent = |k: usize| {
            let (lo, hi) = outline.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p[k]), hi.max(p[k])));
            (hi - lo).max(0.0)
        };
        let size = extent(0).max(extent(1));
        let links = Links { l1: arm.l1, l2: arm.l2 };
        let spacing = if size > 0.0 { size / 10.0 } else { 0.05 * (links.l1 + links.l2) };
        ArmView {
            links,
            contour: contour.clone(),
            outline,
            spacing,
            trail: Trail::new(TRAIL_SECONDS, TRAIL_SPACING),
            start: TrialStart::default(),
        }
    }

    /// Stamp the view's messages on the trial's time base (see [`crate::trial_clock`]).
    pub fn set_start(&mut self, start: TrialStart) {
        self.start = start;
    }

    /// Take one cycle's record: the trail follows the tip.
    pub fn observe<R>(&mut self, r: &ControlRecord<R>) {
        self.trail.push(r.t, r.y);
    }

    /// `/tf` for a record.
    pub fn transforms<R>(&self, r: &ControlRecord<R>) -> FrameTransforms {
        arm_view::transforms(self.start.log_time_ns(r.t), r.q, &self.links)
    }

    /// `/scene` for a record: every entity, whole (a viewer that joins late
    /// sees everything at the next update).
    pub fn scene<R>(&self, r: &ControlRecord<R>) -> SceneUpdate {
        let ns = self.start.log_time_ns(r.t);
        let width = 0.006 * (self.links.l1 + self.links.l2);
        SceneUpdate {
            deletions: vec![],
            entities: vec![
                arm_view::link(ns, "link1", self.links.l1, &self.links),
                arm_view::link(ns, "link2", self.links.l2, &self.links),
                arm_view::polyline(ns, "contour", &self.outline, true, width, colors::CONTOUR),
                arm_view::polyline(ns, "trail", &self.trail.points(), false, width, colors::TRAIL),
                arm_view::arrows(ns, "field", &self.field_near(r.y), self.arrow_scale(r.y), &self.links),
            ],
        }
    }

    /// The desired velocity v(y) (the field (9) follows) on the grid around the tip.
    fn field_near(&self, tip: [f64; 2]) -> Vec<([f64; 2], [f64; 2])> {
        let half = FIELD_GRID / 2;
        let mut out = Vec::with_capacity((FIELD_GRID * FIELD_GRID) as usize);
        for i in -half..=half {
            for j in -half..=half {
                let p = [tip[0] + i as f64 * self.spacing, tip[1] + j as f64 * self.spacing];
                let v = self.contour.velocity(&Vec2::new(p[0], p[1]));
                if v.x.is_finite() && v.y.is_finite() {
                    out.push((p, [v.x, v.y]));
                }
            }
        }
        out
    }

    /// Metres of arrow per m/s: the fastest arrow on the grid spans most of a
    /// grid step, so the arrows never overlap.
    fn arrow_scale(&self, tip: [f64; 2]) -> f64 {
        let fastest = self.field_near(tip).iter().map(|(_, v)| v[0].hypot(v[1])).fold(0.0, f64::max);
        if fastest > 0.0 {
            0.9 * self.spacing / fastest
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(q: [f64; 2], y: [f64; 2]) -> ControlRecord<()> {
        ControlRecord { t: 1.5, q, y, ..Default::default() }
    }

    #[test]
    fn the_scene_draws_the_contour_the_set_up_gives() {
        let setup = crate::config::Setup::embedded_default();
        let mut view = ArmView::of(&setup.arm, &setup.contour);
        let q = [1.0471975511965976, 1.7453292519943295];
        let y = arm::forward(&setup.arm, &arm::Vec2::new(q[0], q[1]));
        let r = record(q, [y.x, y.y]);
        view.observe(&r);
        let scene = view.scene(&r);
        let ids: Vec<&str> = scene.entities.iter().map(|e| e.id.as_str()).collect();
        assert_eq!(ids, ["link1", "link2", "contour", "trail", "field"]);
        let contour = &scene.entities[2].lines[0];
        for p in &contour.points {
            let e = setup.contour.contouring_error(&arm::Vec2::new(p.x, p.y));
            assert!(e.abs() < 1e-9, "a drawn contour point {e} m off the contour");
        }
        assert_eq!(scene.entities[4].arrows.len(), 25);
        let tf = view.transforms(&r);
        assert_eq!(tf.transforms[0].timestamp.nanos(), 1_500_000_000);
    }
}
