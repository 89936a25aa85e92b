//! Plane geometry on the table: object frames, boxes, signed distances
//! and the small colour helpers every stage shares.

/// World → object-local transform on the table plane.
#[derive(Debug, Clone, Copy)]
pub(super) struct Local {
    pub(super) cx: f32,
    pub(super) cy: f32,
    pub(super) c: f32,
    pub(super) s: f32,
}

impl Local {
    pub(super) fn new(center: [f64; 2], yaw: f64) -> Self {
        Self {
            cx: center[0] as f32,
            cy: center[1] as f32,
            c: yaw.cos() as f32,
            s: yaw.sin() as f32,
        }
    }
    #[inline]
    pub(super) fn to_local(self, x: f32, y: f32) -> (f32, f32) {
        let (dx, dy) = (x - self.cx, y - self.cy);
        (self.c * dx + self.s * dy, -self.s * dx + self.c * dy)
    }
    pub(super) fn to_world(self, lx: f32, ly: f32) -> [f32; 2] {
        [
            self.cx + self.c * lx - self.s * ly,
            self.cy + self.s * lx + self.c * ly,
        ]
    }
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Bbox {
    pub(super) x0: f32,
    pub(super) y0: f32,
    pub(super) x1: f32,
    pub(super) y1: f32,
}

impl Bbox {
    /// Holds nothing, and is the identity of [`Bbox::union`].
    pub(super) const EMPTY: Bbox = Bbox {
        x0: f32::INFINITY,
        y0: f32::INFINITY,
        x1: f32::NEG_INFINITY,
        y1: f32::NEG_INFINITY,
    };
    /// Whether the box spans any x at all ([`Bbox::EMPTY`] does not).
    pub(super) fn spans(&self) -> bool {
        self.x0 <= self.x1
    }
    pub(super) fn around(center: [f32; 2], radius: f32) -> Self {
        Self {
            x0: center[0] - radius,
            y0: center[1] - radius,
            x1: center[0] + radius,
            y1: center[1] + radius,
        }
    }
    pub(super) fn union(self, o: Bbox) -> Bbox {
        Bbox {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
        }
    }
    /// Whether `o` widened by `m` overlaps this box.
    #[inline]
    pub(super) fn overlaps(&self, o: &Bbox, m: f32) -> bool {
        self.x1 > o.x0 - m && self.x0 < o.x1 + m && self.y1 > o.y0 - m && self.y0 < o.y1 + m
    }
    #[inline]
    pub(super) fn contains(&self, x: f32, y: f32, m: f32) -> bool {
        x > self.x0 - m && x < self.x1 + m && y > self.y0 - m && y < self.y1 + m
    }
}

#[inline]
pub(super) fn sd_round_rect(lx: f32, ly: f32, hx: f32, hy: f32, r: f32) -> f32 {
    let qx = lx.abs() - (hx - r);
    let qy = ly.abs() - (hy - r);
    let (ox, oy) = (qx.max(0.0), qy.max(0.0));
    (ox * ox + oy * oy).sqrt() + qx.max(qy).min(0.0) - r
}

#[inline]
pub(super) fn dist2_segment(px: f32, py: f32, a: [f32; 2], b: [f32; 2]) -> f32 {
    let (bx, by) = (b[0] - a[0], b[1] - a[1]);
    let (qx, qy) = (px - a[0], py - a[1]);
    let t = ((qx * bx + qy * by) / (bx * bx + by * by).max(1e-12)).clamp(0.0, 1.0);
    let (dx, dy) = (qx - t * bx, qy - t * by);
    dx * dx + dy * dy
}

#[inline]
pub(super) fn dist_segment(px: f32, py: f32, a: [f32; 2], b: [f32; 2]) -> f32 {
    dist2_segment(px, py, a, b).sqrt()
}

/// Soft fall-off (1 + x/4)⁻⁴ ≈ exp(−x) for x ≥ 0 (same shape, slightly
/// longer tail): a libm exp per pixel was measurable in the frame time.
#[inline(always)]
pub(super) fn soft_exp_neg(x: f32) -> f32 {
    let q = 1.0 + 0.25 * x.max(0.0);
    let q2 = q * q;
    1.0 / (q2 * q2)
}

#[inline]
pub(super) fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[inline]
pub(super) fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[inline]
pub(super) fn scale3(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
