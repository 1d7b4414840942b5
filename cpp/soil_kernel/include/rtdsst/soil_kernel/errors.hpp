// Exceptions of the soil kernel.
#pragma once

#include <stdexcept>

namespace rtdsst {

/// The model handed to the kernel (matrices, time step, method) is not valid.
///
/// Raised only at construction. The Python binding maps it to
/// ``rtdsst.errors.ModelError`` (a ``ValueError``).
class ModelInvalid : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

/// An argument of a per-call method (input vector, state) is not valid.
///
/// The Python binding maps it to ``ValueError``.
class ArgumentInvalid : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

}  // namespace rtdsst
