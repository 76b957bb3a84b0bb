//! Air drag ([`crate::model::Air`]): the linear drag `f_i = −c A_i (v'_i − w)` at the step's
//! end velocity `v'_i = (y_i − x̂_i)/ĥ` (implicit Euler: `x̂ = x`, `ĥ = h`; BDF2:
//! `x̂ = (4x − x₋)/3`, `ĥ = 2h/3`) is the gradient of `c A_i/(2ĥ) ‖y_i − x̂_i − ĥ w‖²`. Times
//! `ĥ²`, the scale of the step's potential, it is one more quadratic in `y_i`, of weight
//! `ĥ c A_i` about `x̂_i + ĥ w`, folded into the inertia weight and target as the attachments
//! are ([`super::attachment`]): every method solves the step with the drag in it, exactly, and
//! its force residual counts the drag as a force of the step's equations. Against still air
//! the drag's power `−c A_i |v_i|²` is never positive: it only takes energy out.

use crate::math::{Real, Vec3};
use crate::model::Model;
use rayon::prelude::*;

/// Folds the drag into the step's inertia weights and targets: `inertia` holds the weights so
/// far (the masses, with any springs), `predicted` the matching targets; `origin(i)` is `x̂_i`.
pub fn fold(
    model: &Model,
    hat: Real,
    origin: impl Fn(usize) -> Vec3 + Sync,
    inertia: &mut [Real],
    predicted: &mut [Vec3],
) {
    let air = model.air;
    if !air.is_active() {
        return;
    }
    inertia
        .par_iter_mut()
        .zip(predicted.par_iter_mut())
        .enumerate()
        .for_each(|(i, (m, p))| {
            if model.kinematic[i] {
                return;
            }
            let w = hat * air.drag * model.volumes[i];
            *p = (*p * *m + (origin(i) + air.wind * hat) * w) / (*m + w);
            *m += w;
        });
}
