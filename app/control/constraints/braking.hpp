// braking_speed (mirrors braking.py): the largest speed toward a boundary `margin` away that can
// still be braked at `decel` without crossing it: u dt + u^2 / (2 decel) = margin,
// u = decel (sqrt(dt^2 + 2 max(margin, 0) / decel) - dt).
#pragma once

#include <algorithm>
#include <cmath>

namespace orbit {

inline double braking_speed(double margin, double decel, double dt) {
  const double m = std::max(margin, 0.0);
  return decel * (std::sqrt(dt * dt + 2.0 * m / decel) - dt);
}

}  // namespace orbit
