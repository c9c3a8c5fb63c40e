//! Small discrete filters for the baselines, discretized with Tustin for the period passed to `step` (and
//! re-designed only when that period changes).

/// A continuous biquad (n2·s² + n1·s + n0) / (s² + d1·s + d0), run as a Tustin discretization in direct
/// form II transposed.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Biquad {
    num: [f64; 3],
    den: [f64; 2],
    dt: f64,
    b: [f64; 3],
    a: [f64; 2],
    s: [f64; 2],
}

impl Biquad {
    pub fn new(num: [f64; 3], den: [f64; 2]) -> Self {
        Biquad {
            num,
            den,
            dt: 0.0,
            b: [0.0; 3],
            a: [0.0; 2],
            s: [0.0; 2],
        }
    }

    fn design(&mut self, dt: f64) {
        let k = 2.0 / dt;
        let k2 = k * k;
        let [n2, n1, n0] = self.num;
        let [d1, d0] = self.den;
        let a0 = k2 + d1 * k + d0;
        self.b = [
            (n2 * k2 + n1 * k + n0) / a0,
            (2.0 * n0 - 2.0 * n2 * k2) / a0,
            (n2 * k2 - n1 * k + n0) / a0,
        ];
        self.a = [(2.0 * d0 - 2.0 * k2) / a0, (k2 - d1 * k + d0) / a0];
        self.dt = dt;
    }

    /// Put the state where a constant input `x` has been applied forever (needs d0 > 0 or n0 = 0).
    pub fn settle(&mut self, x: f64, dt: f64) {
        if self.dt != dt {
            self.design(dt);
        }
        let gain = if self.den[1] != 0.0 {
            self.num[2] / self.den[1]
        } else {
            0.0
        };
        let y = gain * x;
        // DF-II transposed steady state: s1 = b2 x − a2 y, s0 = b1 x − a1 y + s1.
        self.s[1] = self.b[2] * x - self.a[1] * y;
        self.s[0] = self.b[1] * x - self.a[0] * y + self.s[1];
    }

    pub fn step(&mut self, x: f64, dt: f64) -> f64 {
        if self.dt != dt {
            self.design(dt);
        }
        let y = self.b[0] * x + self.s[0];
        self.s[0] = self.b[1] * x - self.a[0] * y + self.s[1];
        self.s[1] = self.b[2] * x - self.a[1] * y;
        y
    }
}

/// Band-limited derivative ω·s / (s + ω) by Tustin.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FilteredDerivative {
    bw: f64,
    prev_x: f64,
    y: f64,
    primed: bool,
}

impl FilteredDerivative {
    pub fn new(bw: f64) -> Self {
        FilteredDerivative {
            bw,
            prev_x: 0.0,
            y: 0.0,
            primed: false,
        }
    }

    pub fn set_bandwidth(&mut self, bw: f64) {
        self.bw = bw;
    }

    /// Start from a signal resting at `x`.
    pub fn reset(&mut self, x: f64) {
        self.prev_x = x;
        self.y = 0.0;
        self.primed = true;
    }

    pub fn value(&self) -> f64 {
        self.y
    }

    pub fn step(&mut self, x: f64, dt: f64) -> f64 {
        if !self.primed {
            self.reset(x);
            return 0.0;
        }
        let wt = self.bw * dt;
        self.y = ((2.0 - wt) * self.y + 2.0 * self.bw * (x - self.prev_x)) / (2.0 + wt);
        self.prev_x = x;
        self.y
    }
}
