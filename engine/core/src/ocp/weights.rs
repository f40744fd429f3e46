//! The weight matrix W = {w[i, k]} of paper eq. 8: one weight per task i and knot k = 0..=N, supplied
//! each tick as data. Zero disables a task at that knot.
use super::tasks::TaskId;

/// W[i, k] for `n_tasks` tasks and `n_knots` = N + 1 knots, row-major by task.
#[derive(Clone, Debug, PartialEq)]
pub struct WeightMatrix {
    n_tasks: usize,
    n_knots: usize,
    w: Vec<f64>,
}

/// A weight that cannot be used, with the task and knot it concerns.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("weight of task '{task}' at knot {knot} is {value}: weights must be finite and >= 0")]
pub struct BadWeight {
    pub task: String,
    pub knot: usize,
    pub value: f64,
}

impl WeightMatrix {
    pub fn zeros(n_tasks: usize, n_knots: usize) -> Self {
        WeightMatrix {
            n_tasks,
            n_knots,
            w: vec![0.0; n_tasks * n_knots],
        }
    }
    pub fn n_tasks(&self) -> usize {
        self.n_tasks
    }
    pub fn n_knots(&self) -> usize {
        self.n_knots
    }
    pub fn get(&self, task: TaskId, knot: usize) -> f64 {
        self.w[task.0 * self.n_knots + knot]
    }
    pub fn set(&mut self, task: TaskId, knot: usize, value: f64) {
        self.w[task.0 * self.n_knots + knot] = value;
    }
    /// The weights of one task over the horizon.
    pub fn row(&self, task: TaskId) -> &[f64] {
        &self.w[task.0 * self.n_knots..(task.0 + 1) * self.n_knots]
    }
    pub fn row_mut(&mut self, task: TaskId) -> &mut [f64] {
        &mut self.w[task.0 * self.n_knots..(task.0 + 1) * self.n_knots]
    }
    pub fn fill_row(&mut self, task: TaskId, value: f64) {
        self.row_mut(task).fill(value);
    }

    /// The paper's predictive transition: the task's weight is `before` at knots k <= (t_s - t) / dt and
    /// `after` at knots k > (t_s - t) / dt, so a change at t_s enters the horizon early and slides in.
    pub fn set_switch(
        &mut self,
        task: TaskId,
        t: f64,
        dt: f64,
        t_switch: f64,
        before: f64,
        after: f64,
    ) {
        let threshold = (t_switch - t) / dt;
        for (k, w) in self.row_mut(task).iter_mut().enumerate() {
            *w = if (k as f64) > threshold {
                after
            } else {
                before
            };
        }
    }

    /// Reject NaN, infinite or negative weights, naming the task (`names[i]`) and knot.
    pub fn validate(&self, names: &[String]) -> Result<(), BadWeight> {
        for i in 0..self.n_tasks {
            for (k, &value) in self.row(TaskId(i)).iter().enumerate() {
                if !value.is_finite() || value < 0.0 {
                    let task = names.get(i).cloned().unwrap_or_else(|| format!("#{i}"));
                    return Err(BadWeight {
                        task,
                        knot: k,
                        value,
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn switch_enters_the_horizon_early_and_slides_in() {
        let mut w = WeightMatrix::zeros(1, 21);
        // switch at 7.0 s seen from t = 6.55 s with dt = 0.1: knots k > 4.5 get the new weight
        w.set_switch(TaskId(0), 6.55, 0.1, 7.0, 100.0, 1.0);
        assert_eq!(&w.row(TaskId(0))[..5], &[100.0; 5]);
        assert!(w.row(TaskId(0))[5..].iter().all(|&x| x == 1.0));
        // after the switch time every knot has the new weight
        w.set_switch(TaskId(0), 7.01, 0.1, 7.0, 100.0, 1.0);
        assert!(w.row(TaskId(0)).iter().all(|&x| x == 1.0));
    }

    #[test]
    fn nan_and_negative_weights_name_task_and_knot() {
        let names = vec!["ee".to_string(), "base".to_string()];
        let mut w = WeightMatrix::zeros(2, 3);
        w.set(TaskId(1), 2, f64::NAN);
        let e = w.validate(&names).unwrap_err();
        assert_eq!((e.task.as_str(), e.knot), ("base", 2));
        w.set(TaskId(1), 2, -1.0);
        assert_eq!(
            w.validate(&names).unwrap_err().to_string(),
            "weight of task 'base' at knot 2 is -1: weights must be finite and >= 0"
        );
    }
}
