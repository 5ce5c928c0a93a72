//! Contact laws between spheres and between a sphere and a flat wall.
//!
//! The geometry of a contact is computed once ([`ContactGeometry`]) and then handed to the
//! model. Models follow LAMMPS `pair_style gran/*` semantics exactly, operation for
//! operation (see `PHYSICS.md` section 2), so that identical input gives identical bits
//! wherever the summation order of forces allows.
//!
//! # Adding a model
//! Write one file beside `hertz_history.rs` with a `force` function taking
//! [`ContactParams`], a [`ContactGeometry`] and the pair's history, add a variant to
//! [`ContactModel`] and one line in [`ContactParams::force`].

mod hertz_history;
mod hooke;
mod hooke_history;

use crate::vec3::{dot, Vec3};
use serde::{Deserialize, Serialize};

/// The contact laws Talus offers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactModel {
    /// LAMMPS `gran/hertz/history`: Hertz normal force and tangential spring with shear
    /// history, both scaled by `sqrt(overlap * R_eff)`.
    HertzHistory,
    /// LAMMPS `gran/hooke/history`: linear spring-dashpot with shear history.
    HookeHistory,
    /// LAMMPS `gran/hooke`: linear spring-dashpot, tangential force from damping only.
    Hooke,
}

impl ContactModel {
    /// The model's name as written in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            ContactModel::HertzHistory => "hertz_history",
            ContactModel::HookeHistory => "hooke_history",
            ContactModel::Hooke => "hooke",
        }
    }

    /// Parses a scenario-file name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "hertz_history" => Some(ContactModel::HertzHistory),
            "hooke_history" => Some(ContactModel::HookeHistory),
            "hooke" => Some(ContactModel::Hooke),
            _ => None,
        }
    }

    /// `true` for models that keep a tangential displacement per contact.
    pub fn has_history(self) -> bool {
        !matches!(self, ContactModel::Hooke)
    }
}

/// Coefficients of one contact law (one pair of particle types, or one wall).
///
/// Units follow LAMMPS: for Hertz models `kn`, `kt` are force/area and `gamma_n`,
/// `gamma_t` are 1/(time*length); for Hooke models force/length and 1/time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactParams {
    /// Which law.
    pub model: ContactModel,
    /// Normal elastic constant.
    pub kn: f64,
    /// Tangential elastic constant (LAMMPS default `kn * 2 / 7`).
    pub kt: f64,
    /// Normal viscoelastic damping constant.
    pub gamma_n: f64,
    /// Tangential damping constant as used (already zero when tangential damping is off;
    /// LAMMPS default `gamma_n / 2`).
    pub gamma_t: f64,
    /// Coulomb friction coefficient.
    pub mu: f64,
    /// LAMMPS `limit_damping`: clamp an attractive normal force to zero.
    pub limit_damping: bool,
}

impl ContactParams {
    /// Builds the coefficients with LAMMPS defaults: `kt = kn*2/7` and `gamma_t =
    /// gamma_n/2` when not given, and `gamma_t = 0` when `tangential_damping` is false
    /// (LAMMPS `dampflag = 0`).
    pub fn new(
        model: ContactModel,
        kn: f64,
        kt: Option<f64>,
        gamma_n: f64,
        gamma_t: Option<f64>,
        mu: f64,
        tangential_damping: bool,
    ) -> Self {
        // LAMMPS pair_gran_hooke_history.cpp settings(): kt = kn * 2.0/7.0; gammat = 0.5 * gamman
        let kt = kt.unwrap_or(kn * 2.0 / 7.0);
        let gamma_t = if tangential_damping {
            gamma_t.unwrap_or(0.5 * gamma_n)
        } else {
            0.0
        };
        ContactParams {
            model,
            kn,
            kt,
            gamma_n,
            gamma_t,
            mu,
            limit_damping: false,
        }
    }

    /// The paper's `gran/hertz/history 2570000 NULL 5000 NULL 0.5 1` (cgs).
    pub fn paper_cgs() -> Self {
        Self::new(
            ContactModel::HertzHistory,
            2.57e6,
            None,
            5000.0,
            None,
            0.5,
            true,
        )
    }

    /// Problems with the coefficients, as messages naming the key.
    pub fn validate(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (name, v) in [
            ("kn", self.kn),
            ("kt", self.kt),
            ("gamma_n", self.gamma_n),
            ("gamma_t", self.gamma_t),
            ("mu", self.mu),
        ] {
            if !v.is_finite() || v < 0.0 {
                out.push(format!("{name} must be a finite number >= 0 (got {v})"));
            }
        }
        if self.kn <= 0.0 {
            out.push("kn must be > 0".into());
        }
        if self.model.has_history() && self.kt <= 0.0 && self.mu > 0.0 {
            out.push("kt must be > 0 for a history model with friction".into());
        }
        out
    }

    /// Force on particle `i` and the torque vector `t` of one contact: particle `i` gets
    /// `torque -= R_i t`, its partner `torque -= R_j t`. `hertz` is the Hertz factor
    /// `sqrt(overlap R_i R_j / R_sum)` (or `sqrt(overlap R)` for a wall); it is ignored by
    /// Hooke models. `update` is false during a set-up evaluation (history left as it is).
    #[inline(always)]
    pub fn force(
        &self,
        g: &ContactGeometry,
        hertz: f64,
        history: &mut Vec3,
        update: bool,
        dt: f64,
    ) -> (Vec3, Vec3) {
        match self.model {
            ContactModel::HertzHistory => hertz_history::force(self, g, hertz, history, update, dt),
            ContactModel::HookeHistory => hooke_history::force(self, g, history, update, dt),
            ContactModel::Hooke => hooke::force(self, g),
        }
    }
}

/// What every contact law needs to know about one contact, computed once. `dx` points from
/// the partner (or the closest wall point) to particle `i`.
#[derive(Clone, Copy, Debug)]
pub struct ContactGeometry {
    /// Separation vector, partner to `i`.
    pub dx: Vec3,
    /// Centre distance.
    pub r: f64,
    /// `1 / r`.
    pub rinv: f64,
    /// `1 / r^2`.
    pub rsqinv: f64,
    /// `R_sum - r` (positive in contact).
    pub overlap: f64,
    /// `v_r . dx`.
    pub vnnr: f64,
    /// Relative tangential velocity at the contact point.
    pub vtr: Vec3,
    /// Effective mass.
    pub meff: f64,
}

impl ContactGeometry {
    /// Geometry of a sphere pair in contact (`rsq < R_sum^2` already checked), following
    /// LAMMPS `pair_gran_hooke_history.cpp` line by line.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn pair(
        dx: Vec3,
        rsq: f64,
        radsum: f64,
        vi: Vec3,
        vj: Vec3,
        wi: Vec3,
        wj: Vec3,
        radi: f64,
        radj: f64,
        meff: f64,
    ) -> Self {
        let r = rsq.sqrt();
        let rinv = 1.0 / r;
        let rsqinv = 1.0 / rsq;
        // relative translational velocity, its normal and tangential parts
        let vr = [vi[0] - vj[0], vi[1] - vj[1], vi[2] - vj[2]];
        let vnnr = dot(vr, dx);
        let vn = [
            dx[0] * vnnr * rsqinv,
            dx[1] * vnnr * rsqinv,
            dx[2] * vnnr * rsqinv,
        ];
        let vt = [vr[0] - vn[0], vr[1] - vn[1], vr[2] - vn[2]];
        // relative rotational velocity w_r = (R_i w_i + R_j w_j) / r
        let wr = [
            (radi * wi[0] + radj * wj[0]) * rinv,
            (radi * wi[1] + radj * wj[1]) * rinv,
            (radi * wi[2] + radj * wj[2]) * rinv,
        ];
        let vtr = tangential_contact_velocity(vt, dx, wr);
        ContactGeometry {
            dx,
            r,
            rinv,
            rsqinv,
            overlap: radsum - r,
            vnnr,
            vtr,
            meff,
        }
    }

    /// Geometry of a sphere touching a flat, fixed wall (`rsq <= R^2` already checked),
    /// following LAMMPS `fix_wall_gran.cpp`: the wall is a sphere of infinite radius and
    /// mass, `meff = m_i` and `w_r = R_i w_i / r`.
    #[inline(always)]
    pub fn wall(dx: Vec3, rsq: f64, radius: f64, v: Vec3, w: Vec3, mass: f64) -> Self {
        let r = rsq.sqrt();
        let rinv = 1.0 / r;
        let rsqinv = 1.0 / rsq;
        let vnnr = dot(v, dx);
        let vn = [
            dx[0] * vnnr * rsqinv,
            dx[1] * vnnr * rsqinv,
            dx[2] * vnnr * rsqinv,
        ];
        let vt = [v[0] - vn[0], v[1] - vn[1], v[2] - vn[2]];
        let wr = [
            radius * w[0] * rinv,
            radius * w[1] * rinv,
            radius * w[2] * rinv,
        ];
        let vtr = tangential_contact_velocity(vt, dx, wr);
        ContactGeometry {
            dx,
            r,
            rinv,
            rsqinv,
            overlap: radius - r,
            vnnr,
            vtr,
            meff: mass,
        }
    }
}

/// `v_t - dx x w_r`, written as LAMMPS writes it.
#[inline(always)]
fn tangential_contact_velocity(vt: Vec3, dx: Vec3, wr: Vec3) -> Vec3 {
    [
        vt[0] - (dx[2] * wr[1] - dx[1] * wr[2]),
        vt[1] - (dx[0] * wr[2] - dx[2] * wr[0]),
        vt[2] - (dx[1] * wr[0] - dx[0] * wr[1]),
    ]
}

/// Effective mass with LAMMPS' frozen-partner rule: `m_i m_j / (m_i + m_j)`, but the
/// other particle's mass when one partner is frozen.
#[inline(always)]
pub fn effective_mass(mi: f64, mj: f64, frozen_i: bool, frozen_j: bool) -> f64 {
    let mut meff = mi * mj / (mi + mj);
    if frozen_i {
        meff = mj;
    }
    if frozen_j {
        meff = mi;
    }
    meff
}

/// The tangential spring-dashpot with shear history shared by the history models
/// (`polyhertz` = 1 for Hooke), LAMMPS `pair_gran_hertz_history.cpp`:
/// history update `s += v_tr dt`, projection onto the tangent plane, `f_s = -h (k_t s +
/// m_eff gamma_t v_tr)`, and the Coulomb rescale of `s` when `|f_s| > mu |F_n|`.
#[inline(always)]
pub(crate) fn history_contact(
    p: &ContactParams,
    g: &ContactGeometry,
    polyhertz: f64,
    ccel: f64,
    shear: &mut Vec3,
    update: bool,
    dt: f64,
) -> (Vec3, Vec3) {
    let dx = g.dx;
    let vtr = g.vtr;
    if update {
        shear[0] += vtr[0] * dt;
        shear[1] += vtr[1] * dt;
        shear[2] += vtr[2] * dt;
    }
    let shrmag2 = shear[0] * shear[0] + shear[1] * shear[1] + shear[2] * shear[2];
    // rotate shear displacements onto the tangent plane
    let mut rsht = shear[0] * dx[0] + shear[1] * dx[1] + shear[2] * dx[2];
    rsht *= g.rsqinv;
    if update {
        shear[0] -= rsht * dx[0];
        shear[1] -= rsht * dx[1];
        shear[2] -= rsht * dx[2];
    }
    // tangential force = shear spring + tangential velocity damping
    let mgt = g.meff * p.gamma_t;
    let mut fs = [
        -polyhertz * (p.kt * shear[0] + mgt * vtr[0]),
        -polyhertz * (p.kt * shear[1] + mgt * vtr[1]),
        -polyhertz * (p.kt * shear[2] + mgt * vtr[2]),
    ];
    // Coulomb limit: rescale the history so that the spring stays on the friction cone
    let fsmag2 = fs[0] * fs[0] + fs[1] * fs[1] + fs[2] * fs[2];
    let fn_ = p.mu * (ccel * g.r).abs();
    // LAMMPS tests sqrt(|f_s|^2) > fn. The root is only taken when the squared comparison
    // is too close to call: with correctly rounded sqrt and products (unit roundoff
    // u = 2^-53), |f_s|^2 < fn^2 (1 - 8u) implies sqrt(|f_s|^2) <= fn and
    // |f_s|^2 > fn^2 (1 + 8u) implies sqrt(|f_s|^2) > fn, so the outcome is LAMMPS' bit
    // for bit; tiny fn (fn^2 near underflow) always takes the root.
    let fn2 = fn_ * fn_;
    let sliding = if fn2 > 1e-290 && fsmag2 < fn2 * (1.0 - 4.0 * f64::EPSILON) {
        false
    } else if fn2 > 1e-290 && fsmag2 > fn2 * (1.0 + 4.0 * f64::EPSILON) {
        true
    } else {
        fsmag2.sqrt() > fn_
    };
    if sliding {
        // |s| != 0 exactly when |s|^2 != 0
        if shrmag2 != 0.0 {
            let ratio = fn_ / fsmag2.sqrt();
            for k in 0..3 {
                let c = mgt * vtr[k] / p.kt;
                shear[k] = ratio * (shear[k] + c) - c;
                fs[k] *= ratio;
            }
        } else {
            fs = [0.0; 3];
        }
    }
    let f = [
        dx[0] * ccel + fs[0],
        dx[1] * ccel + fs[1],
        dx[2] * ccel + fs[2],
    ];
    let tor = [
        g.rinv * (dx[1] * fs[2] - dx[2] * fs[1]),
        g.rinv * (dx[2] * fs[0] - dx[0] * fs[2]),
        g.rinv * (dx[0] * fs[1] - dx[1] * fs[0]),
    ];
    (f, tor)
}
