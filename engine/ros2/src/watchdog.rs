//! `Watchdog`: how long the node waits for a valid, fresh state after each command before it stops the
//! robot, and the one line that says why it did.
use std::time::{Duration, Instant};

/// The time a fresh state may take, and the deadline of the one awaited now.
#[derive(Clone, Debug)]
pub struct Watchdog {
    timeout: Duration,
    topic: String,
}

impl Watchdog {
    /// Stop when no valid state arrives on `topic` within `timeout_s` of a command.
    pub fn new(timeout_s: f64, topic: &str) -> Self {
        Watchdog {
            timeout: Duration::from_secs_f64(timeout_s),
            topic: topic.to_string(),
        }
    }

    pub fn timeout_s(&self) -> f64 {
        self.timeout.as_secs_f64()
    }

    /// The deadline of a state awaited from `now`.
    pub fn deadline(&self, now: Instant) -> Instant {
        now + self.timeout
    }

    /// Why the robot is stopped when the deadline passed; `last_refusal` is the latest message that
    /// arrived but was refused, if any.
    pub fn expired(&self, last_refusal: Option<&str>) -> String {
        let mut why = format!(
            "no valid state on {} within {:.3} s",
            self.topic,
            self.timeout_s()
        );
        if let Some(r) = last_refusal {
            why.push_str(&format!(" (the last message was refused: {r})"));
        }
        why
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reason_names_the_topic_the_time_and_the_last_refusal() {
        let w = Watchdog::new(0.2, "/joint_states");
        let t = Instant::now();
        assert_eq!(w.deadline(t) - t, Duration::from_millis(200));
        assert_eq!(
            w.expired(None),
            "no valid state on /joint_states within 0.200 s"
        );
        assert!(w
            .expired(Some("stale state"))
            .ends_with("refused: stale state)"));
    }
}
