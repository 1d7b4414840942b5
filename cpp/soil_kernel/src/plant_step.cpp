#include "rtdsst/soil_kernel/plant_step.hpp"

#include <cmath>
#include <string>
#include <utility>

#include "rtdsst/soil_kernel/errors.hpp"

namespace rtdsst {

PlantStep::PlantStep(StateSpaceKernel kernel, std::shared_ptr<CommandGovernor> governor,
                     int delay_samples, double quantization, bool noisy)
    : kernel_(std::move(kernel)),
      governor_(std::move(governor)),
      delay_samples_(delay_samples),
      quantization_(quantization),
      noisy_(noisy) {
  if (kernel_.n_inputs() != 2 || kernel_.n_outputs() < 1) {
    throw ModelInvalid("plant: the kernel must have 2 inputs (u_old, u_new) and at least 1 output; got " +
                       std::to_string(kernel_.n_inputs()) + " and " + std::to_string(kernel_.n_outputs()));
  }
  if (delay_samples < 0) throw ModelInvalid("plant: delay_samples must be >= 0");
  if (!(std::isfinite(quantization) && quantization >= 0.0)) {
    throw ModelInvalid("plant: quantization must be a finite number >= 0");
  }
  history_.assign(static_cast<std::size_t>(delay_samples) + 2, 0.0);
  reset();
}

void PlantStep::reset() noexcept {
  kernel_.reset();
  std::fill(history_.begin(), history_.end(), 0.0);
  head_ = 0;
  inputs_[0] = inputs_[1] = 0.0;
  applied_command_ = true_acceleration_ = 0.0;
}

void PlantStep::step(double command, double* out, double noise) noexcept {
  double u;
  if (governor_) {
    u = governor_->step(command);
  } else {
    u = std::isfinite(command) ? command : 0.0;
  }
  applied_command_ = u;
  const std::size_t size = history_.size();
  head_ = (head_ + 1) % size;
  history_[head_] = u;
  const std::size_t delay = static_cast<std::size_t>(delay_samples_);  // < size - 1
  inputs_[1] = history_[(head_ + size - delay) % size];
  inputs_[0] = history_[(head_ + size - delay - 1) % size];
  kernel_.step(inputs_, out);
  true_acceleration_ = out[0];
  if (noisy_) out[0] += noise;  // only then: adding 0 would turn a -0.0 reading into +0.0
  if (quantization_ > 0.0) out[0] = quantization_ * std::floor(out[0] / quantization_ + 0.5);
}

}  // namespace rtdsst
