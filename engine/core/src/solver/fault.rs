//! `FaultLadder`: the hold-then-stop fault handling both controllers share (the MPC and the IK-WBC
//! baseline). A failed tick is bridged (`Holding`) for at most `max_hold_ticks`; after that a safe stop
//! brakes every control to zero within its deceleration limit (`Stopping`, then `Stopped`), latched until
//! `reset`. How a tick is bridged is the controller's: the MPC follows its previous plan, the IK-WBC
//! brakes its last command.
use nalgebra::DVector;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlMode {
    /// the QP solved; its first control is applied
    Tracking,
    /// the QP failed and the tick is bridged: the MPC follows its previous plan, the IK-WBC brakes
    /// its last command (`TickReport::failed_ticks` counts the ticks since the last good solve)
    Holding,
    /// the hold budget ran out: decelerating to zero
    Stopping,
    /// at rest after a safe stop
    Stopped,
}

impl ControlMode {
    /// "tracking", "holding", "stopping" or "stopped"
    pub fn as_str(self) -> &'static str {
        match self {
            ControlMode::Tracking => "tracking",
            ControlMode::Holding => "holding",
            ControlMode::Stopping => "stopping",
            ControlMode::Stopped => "stopped",
        }
    }
}

/// The mode of a controller and the failed ticks behind it, with the hold budget and the braking ramp
/// of the safe stop.
#[derive(Clone, Debug)]
pub struct FaultLadder {
    /// failed ticks bridged before the safe stop
    max_hold_ticks: usize,
    /// deceleration limit per control while braking (rad/s^2 or m/s^2)
    stop_decel: Vec<f64>,
    /// control period, s
    tick_s: f64,
    mode: ControlMode,
    failed_ticks: usize,
}

impl FaultLadder {
    /// A ladder at `Tracking`; `stop_decel` has one entry per control.
    pub fn new(max_hold_ticks: usize, stop_decel: Vec<f64>, tick_s: f64) -> Self {
        FaultLadder {
            max_hold_ticks,
            stop_decel,
            tick_s,
            mode: ControlMode::Tracking,
            failed_ticks: 0,
        }
    }

    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    /// Failed ticks since the last good one.
    pub fn failed_ticks(&self) -> usize {
        self.failed_ticks
    }

    /// A safe stop is under way or done: no more solves until `reset`.
    pub fn is_stopping(&self) -> bool {
        matches!(self.mode, ControlMode::Stopping | ControlMode::Stopped)
    }

    /// Back to `Tracking` with no failed ticks (clears a latched stop).
    pub fn reset(&mut self) {
        self.failed_ticks = 0;
        self.mode = ControlMode::Tracking;
    }

    /// A good tick: `Tracking`, the failed ticks cleared.
    pub fn track(&mut self) {
        self.reset();
    }

    /// A failed tick: counts it and returns whether it may be bridged (`Holding`): within the hold
    /// budget and `can_hold` (the controller has something to bridge with). When it returns false the
    /// mode is unchanged and the caller brakes with `stop`.
    #[must_use]
    pub fn fail(&mut self, can_hold: bool) -> bool {
        self.failed_ticks += 1;
        let hold = can_hold && self.failed_ticks <= self.max_hold_ticks;
        if hold {
            self.mode = ControlMode::Holding;
        }
        hold
    }

    /// One tick of the safe stop: brake `u` and enter `Stopping` (still moving) or `Stopped`.
    pub fn stop(&mut self, u: &mut DVector<f64>) {
        self.mode = if self.brake(u) {
            ControlMode::Stopping
        } else {
            ControlMode::Stopped
        };
    }

    /// One braking tick of `u` without changing the mode; returns whether any control still moves.
    pub fn brake(&self, u: &mut DVector<f64>) -> bool {
        brake(u, &self.stop_decel, self.tick_s)
    }
}

/// One tick of a safe stop: every control moves toward zero by at most its deceleration limit
/// (`stop_decel[i]`, per second) times `tick_s`; `stop_decel` has one entry per control. Returns
/// whether any control is still moving.
pub fn brake(u: &mut DVector<f64>, stop_decel: &[f64], tick_s: f64) -> bool {
    let mut moving = false;
    for (i, v) in u.iter_mut().enumerate() {
        let dv = stop_decel[i] * tick_s;
        *v = if v.abs() <= dv {
            0.0
        } else {
            *v - dv * v.signum()
        };
        moving |= *v != 0.0;
    }
    moving
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_for_the_budget_then_brakes_to_a_latched_stop() {
        let mut ladder = FaultLadder::new(2, vec![10.0, 1.0], 0.1);
        let mut u = DVector::from_vec(vec![1.5, -0.05]);
        assert!(ladder.fail(true) && ladder.fail(true));
        assert_eq!(
            (ladder.mode(), ladder.failed_ticks()),
            (ControlMode::Holding, 2)
        );
        assert!(!ladder.fail(true));
        assert_eq!(
            ladder.mode(),
            ControlMode::Holding,
            "fail leaves the stop to the caller"
        );
        ladder.stop(&mut u);
        assert_eq!(ladder.mode(), ControlMode::Stopping);
        assert!((u[0] - 0.5).abs() < 1e-12 && u[1] == 0.0, "{u}");
        assert!(ladder.is_stopping());
        ladder.stop(&mut u);
        assert_eq!(ladder.mode(), ControlMode::Stopped);
        assert!(u.iter().all(|v| *v == 0.0));
        ladder.reset();
        assert_eq!(
            (ladder.mode(), ladder.failed_ticks()),
            (ControlMode::Tracking, 0)
        );
    }

    #[test]
    fn nothing_to_bridge_with_goes_straight_to_the_stop() {
        let mut ladder = FaultLadder::new(10, vec![1.0], 0.01);
        assert!(!ladder.fail(false));
        assert_eq!(ladder.failed_ticks(), 1);
        assert!(ladder.fail(true));
        ladder.track();
        assert_eq!(
            (ladder.mode(), ladder.failed_ticks()),
            (ControlMode::Tracking, 0)
        );
    }
}
