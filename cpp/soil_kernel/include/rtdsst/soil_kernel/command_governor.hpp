// Command governor of the shaking table: keeps the commanded motion viable.
//
// The command is an acceleration held over each sample; its double integral is
// the commanded velocity and displacement. step() clips each command to the range
// that keeps |acceleration| <= A, |velocity| <= V and leaves the commanded state
// able to brake at A before the stroke end (rtdsst.table.limits explains why this
// bounds the true platen too). The arithmetic is written in the order of the
// Python original it replaced, so results are the same to the last bit; step()
// allocates nothing and throws nothing.
#pragma once

namespace rtdsst {

/// Samples whose command the governor changed, by reason (one sample may count in several).
struct GovernorCounts {
  long limited = 0;       ///< samples changed
  long acceleration = 0;  ///< clipped at the acceleration limit
  long velocity = 0;      ///< clipped at the velocity limit
  long stroke = 0;        ///< clipped to brake before the stroke end
  long invalid = 0;       ///< non-finite commands (replaced by 0)
};

class CommandGovernor {
 public:
  /// Limits on the commanded |displacement| [m], |velocity| [m/s], |acceleration|
  /// [m/s^2] and the sample time [s]; each must be finite and > 0 (ModelInvalid).
  /// The stroke used is reduced by A dt^2 / 2 (the overshoot inside a sample), to no
  /// less than half of it.
  CommandGovernor(double stroke, double velocity, double acceleration, double dt);

  /// The limited command; advances the commanded kinematics with it.
  double step(double command) noexcept;

  /// At rest, counters cleared.
  void reset() noexcept;

  double stroke() const noexcept { return stroke_; }
  double velocity() const noexcept { return velocity_; }
  double acceleration() const noexcept { return acceleration_; }
  double dt() const noexcept { return dt_; }
  double displacement_command() const noexcept { return displacement_command_; }
  double velocity_command() const noexcept { return velocity_command_; }
  bool last_limited() const noexcept { return last_limited_; }
  const GovernorCounts& counts() const noexcept { return counts_; }

 private:
  // Largest u with which the state (d, v) can still stop before +stroke, braking at -A.
  double braking_bound(double d, double v) const noexcept;

  double stroke_, velocity_, acceleration_, dt_;
  double displacement_command_ = 0.0;
  double velocity_command_ = 0.0;
  bool last_limited_ = false;
  GovernorCounts counts_;
};

}  // namespace rtdsst
