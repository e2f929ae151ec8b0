// MomentumConstraint (mirrors momentum.py): with no contact and no gravity the centroidal momentum A(q) v is
// constant, zero from rest: EQUALITY rows Ag v = 0, through which the hierarchy eliminates the base; never relaxed.
#pragma once

#include "app/control/constraints/constraint_rows.hpp"

namespace orbit {

class MomentumConstraint {
 public:
  MomentumConstraint() : b_(Vector::Zero(6)) {}

  ConstraintRows rows(const KinematicState& state) const {
    ConstraintRows r;
    r.kind = EQUALITY;
    r.A = &state.Ag;
    r.b = &b_;
    return r;
  }

 private:
  Vector b_;
};

}  // namespace orbit
