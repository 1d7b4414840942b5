#include "rtdsst/soil_kernel/command_governor.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "rtdsst/soil_kernel/errors.hpp"

namespace rtdsst {

namespace {
void require_positive(const char* name, double value) {
  if (!(std::isfinite(value) && value > 0.0)) {
    std::ostringstream text;
    text.precision(17);
    text << "table limits: " << name << " must be a positive number, got " << value;
    throw ModelInvalid(text.str());
  }
}
}  // namespace

CommandGovernor::CommandGovernor(double stroke, double velocity, double acceleration, double dt)
    : stroke_(stroke), velocity_(velocity), acceleration_(acceleration), dt_(dt) {
  require_positive("stroke", stroke);
  require_positive("velocity", velocity);
  require_positive("acceleration", acceleration);
  require_positive("dt", dt);
  // The position may overshoot a sample's end points by at most A dt^2 / 2 inside it.
  stroke_ = std::max(stroke - 0.5 * acceleration * dt * dt, 0.5 * stroke);
}

void CommandGovernor::reset() noexcept {
  displacement_command_ = 0.0;
  velocity_command_ = 0.0;
  last_limited_ = false;
  counts_ = GovernorCounts{};
}

double CommandGovernor::braking_bound(double d, double v) const noexcept {
  const double a = acceleration_, dt = dt_;
  const double c0 = d + 0.5 * v * dt - stroke_;
  if (c0 > 0.0) return -a;
  const double w_max = a * (-0.5 * dt + std::sqrt(0.25 * dt * dt - 2.0 * c0 / a));
  return (w_max - v) / dt;
}

double CommandGovernor::step(double command) noexcept {
  if (!std::isfinite(command)) {
    command = 0.0;
    ++counts_.invalid;
  }
  const double d = displacement_command_, v = velocity_command_, dt = dt_, a = acceleration_;
  const double hi_v = (velocity_ - v) / dt;
  const double lo_v = (-velocity_ - v) / dt;
  const double hi_s = braking_bound(d, v);
  const double lo_s = -braking_bound(-d, -v);
  double u = command;
  bool limited_a = false, limited_v = false, limited_s = false;
  if (u > a) {
    u = a, limited_a = true;
  } else if (u < -a) {
    u = -a, limited_a = true;
  }
  if (u > hi_v) {
    u = hi_v, limited_v = true;
  } else if (u < lo_v) {
    u = lo_v, limited_v = true;
  }
  if (u > hi_s) {
    u = hi_s, limited_s = true;
  } else if (u < lo_s) {
    u = lo_s, limited_s = true;
  }
  // Braking may ask for more than A after a violent command history: A wins.
  u = std::min(std::max(u, -a), a);
  velocity_command_ = v + u * dt;
  displacement_command_ = d + v * dt + 0.5 * u * dt * dt;
  last_limited_ = limited_a || limited_v || limited_s;
  if (last_limited_) {
    ++counts_.limited;
    counts_.acceleration += limited_a;
    counts_.velocity += limited_v;
    counts_.stroke += limited_s;
  }
  return u;
}

}  // namespace rtdsst
