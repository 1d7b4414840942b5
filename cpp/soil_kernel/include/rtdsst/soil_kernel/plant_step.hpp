// One sample of the emulated plant (true table + linear specimen) in one call.
//
// The command goes through the table's governor (optional) and its pure delay
// (whole samples plus a fraction: the held command before and after the fraction,
// u_old and u_new), then one state-space step gives every physical output, the
// first one the platen acceleration, to which the sensor adds the caller's noise
// sample (optional: the random stream stays the caller's) and which it quantises
// (optional).
// Built once; step() allocates nothing and throws nothing.
#pragma once

#include <memory>
#include <vector>

#include "rtdsst/soil_kernel/command_governor.hpp"
#include "rtdsst/soil_kernel/state_space_kernel.hpp"

namespace rtdsst {

class PlantStep {
 public:
  /// ``kernel``: inputs (u_old, u_new), outputs with the platen acceleration first.
  /// ``governor`` may be null (no limits: a non-finite command then becomes 0).
  /// ``delay_samples`` >= 0 whole samples of delay; ``quantization`` >= 0 [m/s^2]
  /// (0: none); ``noisy``: step() adds its ``noise`` to the reading (else it ignores it).
  /// Throws ModelInvalid on a kernel with other than 2 inputs or no output.
  PlantStep(StateSpaceKernel kernel, std::shared_ptr<CommandGovernor> governor, int delay_samples,
            double quantization, bool noisy = false);

  /// Apply ``command`` over one sample; write n_outputs() values to ``out``. ``noise``
  /// [m/s^2] is added to the platen reading before quantisation when the plant is noisy.
  void step(double command, double* out, double noise = 0.0) noexcept;

  /// At rest: kernel state, delay line and last values (not the governor: its owner resets it).
  void reset() noexcept;

  Eigen::Index n_outputs() const noexcept { return kernel_.n_outputs(); }
  double applied_command() const noexcept { return applied_command_; }
  double true_acceleration() const noexcept { return true_acceleration_; }
  const std::shared_ptr<CommandGovernor>& governor() const noexcept { return governor_; }
  int delay_samples() const noexcept { return delay_samples_; }
  double quantization() const noexcept { return quantization_; }
  bool noisy() const noexcept { return noisy_; }

 private:
  StateSpaceKernel kernel_;
  std::shared_ptr<CommandGovernor> governor_;
  int delay_samples_;
  double quantization_;
  bool noisy_;
  std::vector<double> history_;  // ring of the governed commands, newest at head_
  std::size_t head_ = 0;
  double inputs_[2] = {0.0, 0.0};
  double applied_command_ = 0.0;
  double true_acceleration_ = 0.0;
};

}  // namespace rtdsst
