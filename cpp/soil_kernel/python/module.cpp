// pybind11 binding of the soil kernel: module rtdsst._soil_kernel.
//
// All argument checking happens here, before the C++ core is called, so the
// core's hot path (step) can stay allocation-free and exception-free.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <memory>
#include <sstream>
#include <string>

#include "rtdsst/soil_kernel/command_governor.hpp"
#include "rtdsst/soil_kernel/errors.hpp"
#include "rtdsst/soil_kernel/hysteretic_stepper.hpp"
#include "rtdsst/soil_kernel/plant_step.hpp"
#include "rtdsst/soil_kernel/sdof_recurrence.hpp"
#include "rtdsst/soil_kernel/state_space_kernel.hpp"
#include "rtdsst/soil_kernel/validation.hpp"

namespace py = pybind11;

namespace {

using rtdsst::ArgumentInvalid;
using rtdsst::CommandGovernor;
using rtdsst::HystereticStepper;
using rtdsst::ModelInvalid;
using rtdsst::PlantStep;
using rtdsst::StateSpaceKernel;
using Eigen::Index;
using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

// The kernel plus a flag that is set while run() works without the GIL, so
// that another Python thread touching the same instance gets an error instead
// of a data race. Each instance owns everything it mutates: no shared statics.
struct PyKernel {
  explicit PyKernel(StateSpaceKernel&& kernel) : core(std::move(kernel)) {}
  StateSpaceKernel core;
  std::atomic<bool> busy{false};
};

void require_idle(const PyKernel& kernel) {
  if (kernel.busy.load(std::memory_order_acquire)) {
    throw std::runtime_error(
        "this StateSpaceKernel is inside run() in another thread; use one instance per thread");
  }
}

std::string shape_of(const py::array& array) {
  std::ostringstream text;
  text << "(";
  for (py::ssize_t d = 0; d < array.ndim(); ++d) {
    text << array.shape(d) << (array.ndim() == 1 ? "," : (d + 1 < array.ndim() ? ", " : ""));
  }
  text << ")";
  return text.str();
}

std::string type_name(py::handle obj) { return py::str(py::type::of(obj).attr("__name__")); }

// obj as a float64 C-contiguous array (copied only if needed); refuses
// non-numeric input. Error is the exception type (ModelInvalid or ArgumentInvalid).
template <class Error>
DoubleArray as_float64(py::handle obj, const std::string& name, const std::string& expected) {
  if (obj.is_none()) throw Error(name + " is None; expected an array of shape " + expected);
  py::array array = py::array::ensure(obj);
  if (!array) {
    throw Error(name + " must be an array of real numbers of shape " + expected + "; got a " +
                type_name(obj) + " that NumPy cannot turn into an array");
  }
  const char kind = array.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u') {
    throw Error(name + " must hold real numbers (float or int) of shape " + expected +
                "; got dtype " + std::string(py::str(array.dtype())));
  }
  DoubleArray converted = DoubleArray::ensure(array);
  if (!converted) {
    throw Error(name + " could not be converted to float64 (dtype " +
                std::string(py::str(array.dtype())) + ")");
  }
  return converted;
}

Eigen::MatrixXd to_matrix(py::handle obj, const std::string& name, const std::string& expected) {
  DoubleArray array = as_float64<ModelInvalid>(obj, name, expected);
  if (array.ndim() != 2) {
    throw ModelInvalid(name + " must be a 2-D array of shape " + expected + "; got shape " +
                       shape_of(array));
  }
  return Eigen::Map<const RowMajorMatrix>(array.data(), array.shape(0), array.shape(1));
}

[[noreturn]] void raise_not_finite(const std::string& name, const double* values, Index count,
                                   Index row_length) {
  for (Index i = 0; i < count; ++i) {
    if (!std::isfinite(values[i])) {
      std::ostringstream text;
      text << name << " must hold finite numbers; found " << values[i];
      if (row_length > 0) {
        text << " at row " << i / row_length << ", column " << i % row_length;
      } else {
        text << " at [" << i << "]";
      }
      throw ArgumentInvalid(text.str());
    }
  }
  throw ArgumentInvalid(name + " must hold finite numbers");
}

// Pointer to the n values of a 1-D input vector. A C-contiguous float64 array
// is used in place (no copy); anything else is converted into ``keep``.
const double* input_vector(py::handle obj, Index n, const std::string& name, py::object& keep) {
  const double* data = nullptr;
  if (py::array_t<double>::check_(obj)) {
    auto array = py::reinterpret_borrow<py::array>(obj);
    if (array.ndim() == 1 && array.shape(0) == n &&
        (n == 1 || array.strides(0) == static_cast<py::ssize_t>(sizeof(double)))) {
      data = static_cast<const double*>(array.data());
    }
  }
  if (data == nullptr) {
    const std::string expected = "(" + std::to_string(n) + ",)";
    DoubleArray array = as_float64<ArgumentInvalid>(obj, name, expected);
    const bool scalar_ok = array.ndim() == 0 && n == 1;  // a plain float for one input
    if (!scalar_ok && !(array.ndim() == 1 && array.shape(0) == n)) {
      throw ArgumentInvalid(name + " must have shape (n_inputs,) = " + expected + "; got shape " +
                            shape_of(array));
    }
    data = array.data();
    keep = std::move(array);
  }
  if (!rtdsst::all_finite(data, n)) raise_not_finite(name, data, n, 0);
  return data;
}

double* output_vector(py::handle obj, Index n, const std::string& name) {
  const std::string expected = "a writeable C-contiguous float64 array of shape (n_outputs,) = (" +
                               std::to_string(n) + ",)";
  if (!py::array_t<double>::check_(obj)) {
    if (py::isinstance<py::array>(obj)) {
      throw ArgumentInvalid(name + " must be " + expected + "; got dtype " +
                            std::string(py::str(py::reinterpret_borrow<py::array>(obj).dtype())));
    }
    throw ArgumentInvalid(name + " must be " + expected + "; got a " + type_name(obj));
  }
  auto array = py::reinterpret_borrow<py::array>(obj);
  if (array.ndim() != 1 || array.shape(0) != n) {
    throw ArgumentInvalid(name + " must be " + expected + "; got shape " + shape_of(array));
  }
  if (n > 1 && array.strides(0) != static_cast<py::ssize_t>(sizeof(double))) {
    throw ArgumentInvalid(name + " must be " + expected + "; got a non-contiguous view");
  }
  if (!array.writeable()) throw ArgumentInvalid(name + " must be " + expected + "; got a read-only array");
  return static_cast<double*>(array.mutable_data());
}

py::array_t<double> readonly_copy(const Eigen::MatrixXd& matrix) {
  py::array_t<double> out({matrix.rows(), matrix.cols()});
  Eigen::Map<RowMajorMatrix>(out.mutable_data(), matrix.rows(), matrix.cols()) = matrix;
  out.attr("setflags")(py::arg("write") = false);
  return out;
}

rtdsst::KernelOptions parse_options(const std::string& on_unstable, py::handle modal,
                                    bool diagonalize) {
  rtdsst::KernelOptions options;
  options.diagonalize = diagonalize;
  if (on_unstable == "warn") {
    options.allow_unstable = true;
  } else if (on_unstable == "raise") {
    options.allow_unstable = false;
  } else {
    throw ArgumentInvalid("on_unstable must be 'warn' or 'raise'; got '" + on_unstable + "'");
  }
  if (modal.is_none()) {
    options.modal = rtdsst::ModalMode::automatic;
  } else if (py::isinstance<py::bool_>(modal)) {
    options.modal = modal.cast<bool>() ? rtdsst::ModalMode::required : rtdsst::ModalMode::dense;
  } else {
    throw ArgumentInvalid("modal must be None (automatic), True or False; got a " +
                          type_name(modal));
  }
  return options;
}

double to_time_step(py::handle dt) {
  try {
    return dt.cast<double>();
  } catch (const py::cast_error&) {
    throw ModelInvalid("dt (the sample time, s) must be a number; got a " + type_name(dt));
  }
}

void warn_if_unstable(const StateSpaceKernel& kernel) {
  if (kernel.spectral_radius() < 1.0) return;
  std::ostringstream text;
  text.precision(12);
  text << "the discrete system is unstable: spectral radius of Ad = " << kernel.spectral_radius()
       << " >= 1 (dt = " << kernel.dt() << " s, method " << rtdsst::hold_method_name(kernel.method())
       << "), so its response does not decay; pass on_unstable='raise' to refuse such a model";
  py::object category = py::module_::import("rtdsst._soil_kernel").attr("UnstableSystemWarning");
  if (PyErr_WarnEx(category.ptr(), text.str().c_str(), 1) != 0) throw py::error_already_set();
}

// D may be None: zero feedthrough of the shape C and B imply.
Eigen::MatrixXd feedthrough_or_zero(py::handle D, const std::string& name, const Eigen::MatrixXd& C,
                                    const Eigen::MatrixXd& B) {
  if (D.is_none()) return Eigen::MatrixXd::Zero(C.rows(), B.cols());
  return to_matrix(D, name, "(n_outputs, n_inputs)");
}

std::unique_ptr<PyKernel> make_continuous(py::handle A, py::handle B, py::handle C, py::handle D,
                                          py::handle dt, const std::string& method,
                                          const std::string& on_unstable, py::handle modal,
                                          bool diagonalize) {
  const rtdsst::KernelOptions options = parse_options(on_unstable, modal, diagonalize);
  const Eigen::MatrixXd a = to_matrix(A, "A", "(n_states, n_states)");
  const Eigen::MatrixXd b = to_matrix(B, "B", "(n_states, n_inputs)");
  const Eigen::MatrixXd c = to_matrix(C, "C", "(n_outputs, n_states)");
  const Eigen::MatrixXd d = feedthrough_or_zero(D, "D", c, b);
  auto kernel = std::make_unique<PyKernel>(StateSpaceKernel::from_continuous(
      a, b, c, d, to_time_step(dt), rtdsst::parse_hold_method(method), options));
  warn_if_unstable(kernel->core);
  return kernel;
}

std::unique_ptr<PyKernel> make_discrete(py::handle Ad, py::handle Bd, py::handle Cd, py::handle Dd,
                                        py::handle dt, const std::string& on_unstable,
                                        py::handle modal, bool diagonalize) {
  const rtdsst::KernelOptions options = parse_options(on_unstable, modal, diagonalize);
  const Eigen::MatrixXd a = to_matrix(Ad, "Ad", "(n_states, n_states)");
  const Eigen::MatrixXd b = to_matrix(Bd, "Bd", "(n_states, n_inputs)");
  const Eigen::MatrixXd c = to_matrix(Cd, "Cd", "(n_outputs, n_states)");
  const Eigen::MatrixXd d = feedthrough_or_zero(Dd, "Dd", c, b);
  auto kernel = std::make_unique<PyKernel>(
      StateSpaceKernel::from_discrete(a, b, c, d, to_time_step(dt), options));
  warn_if_unstable(kernel->core);
  return kernel;
}

py::array_t<double> step(PyKernel& kernel, py::handle u) {
  require_idle(kernel);
  py::object keep;
  const double* input = input_vector(u, kernel.core.n_inputs(), "u", keep);
  py::array_t<double> y(kernel.core.n_outputs());
  kernel.core.step(input, y.mutable_data());
  return y;
}

void step_into(PyKernel& kernel, py::handle u, py::handle y_out) {
  require_idle(kernel);
  py::object keep;
  const double* input = input_vector(u, kernel.core.n_inputs(), "u", keep);
  double* output = output_vector(y_out, kernel.core.n_outputs(), "y_out");
  kernel.core.step(input, output);
}

// Clears the busy flag however run() leaves.
struct BusyGuard {
  explicit BusyGuard(std::atomic<bool>& flag) : flag_(flag) { flag_.store(true, std::memory_order_release); }
  ~BusyGuard() { flag_.store(false, std::memory_order_release); }
  std::atomic<bool>& flag_;
};

py::array_t<double> run(PyKernel& kernel, py::handle U) {
  require_idle(kernel);
  const Index m = kernel.core.n_inputs(), p = kernel.core.n_outputs();
  const std::string expected = "(n_steps, n_inputs) = (n_steps, " + std::to_string(m) + ")";
  DoubleArray inputs = as_float64<ArgumentInvalid>(U, "U", expected);
  Index n_steps = 0;
  if (inputs.ndim() == 2 && inputs.shape(1) == m) {
    n_steps = inputs.shape(0);
  } else if (inputs.ndim() == 1 && m == 1) {  // one input: a plain 1-D series is fine
    n_steps = inputs.shape(0);
  } else {
    throw ArgumentInvalid("U must have shape " + expected + "; got shape " + shape_of(inputs));
  }
  const double* source = inputs.data();
  if (!rtdsst::all_finite(source, n_steps * m)) raise_not_finite("U", source, n_steps * m, m);
  py::array_t<double> outputs({n_steps, p});
  double* target = outputs.mutable_data();
  // Chunks, so that Ctrl-C is seen within a fraction of a second even in long runs.
  constexpr Index kChunk = 1 << 16;
  BusyGuard guard(kernel.busy);
  for (Index first = 0; first < n_steps; first += kChunk) {
    const Index count = std::min(kChunk, n_steps - first);
    {
      py::gil_scoped_release release;
      kernel.core.run(source + first * m, count, target + first * p);
    }
    if (PyErr_CheckSignals() != 0) throw py::error_already_set();
  }
  return outputs;
}

// Set the state from obj; ``name`` is the argument named in errors.
void set_state(PyKernel& kernel, py::handle obj, const std::string& name) {
  require_idle(kernel);
  const Index n = kernel.core.n_states();
  const std::string expected = "(n_states,) = (" + std::to_string(n) + ",)";
  DoubleArray state = as_float64<ArgumentInvalid>(obj, name, expected);
  if (state.ndim() != 1 || state.shape(0) != n) {
    throw ArgumentInvalid(name + " must have shape " + expected + "; got shape " + shape_of(state));
  }
  if (!rtdsst::all_finite(state.data(), n)) raise_not_finite(name, state.data(), n, 0);
  kernel.core.set_state(Eigen::Map<const Eigen::VectorXd>(state.data(), n));
}

void reset(PyKernel& kernel, py::handle x0) {
  require_idle(kernel);
  if (x0.is_none()) {
    kernel.core.reset();
  } else {
    set_state(kernel, x0, "x0");
  }
}

void translate_model_error(std::exception_ptr error) {
  try {
    if (error) std::rethrow_exception(error);
  } catch (const ModelInvalid& invalid) {
    py::object model_error;
    try {
      model_error = py::module_::import("rtdsst.errors").attr("ModelError");
    } catch (const py::error_already_set&) {
      PyErr_SetString(PyExc_ValueError, invalid.what());  // package not importable
      return;
    }
    PyErr_SetString(model_error.ptr(), invalid.what());
  }
}

std::unique_ptr<PlantStep> make_plant(const PyKernel& kernel, std::shared_ptr<CommandGovernor> governor,
                                      int delay_samples, double quantization, bool noisy) {
  require_idle(kernel);
  return std::make_unique<PlantStep>(kernel.core, std::move(governor), delay_samples, quantization, noisy);
}

void plant_step(PlantStep& plant, double command, py::handle out, double noise) {
  plant.step(command, output_vector(out, plant.n_outputs(), "out"), noise);
}

Eigen::VectorXd to_vector(py::handle obj, const std::string& name) {
  DoubleArray array = as_float64<ModelInvalid>(obj, name, "(n,)");
  if (array.ndim() != 1) {
    throw ModelInvalid(name + " must be a 1-D array; got shape " + shape_of(array));
  }
  return Eigen::Map<const Eigen::VectorXd>(array.data(), array.shape(0));
}

std::unique_ptr<HystereticStepper> make_hysteretic(py::handle M, py::handle C, py::handle K_lin, py::handle T,
                                                   py::handle masses, const std::string& law, py::handle k0,
                                                   py::handle d_y, double alpha, double bw_n, double bw_beta,
                                                   double bw_gamma, double dt, int n_substeps, double tol,
                                                   int max_iter) {
  rtdsst::SpringParams springs;
  if (law == "linear") {
    springs.law = rtdsst::SpringLaw::linear;
  } else if (law == "bilinear") {
    springs.law = rtdsst::SpringLaw::bilinear;
  } else if (law == "bouc-wen") {
    springs.law = rtdsst::SpringLaw::bouc_wen;
  } else {
    throw ModelInvalid("hysteretic stepper: law must be 'linear', 'bilinear' or 'bouc-wen'; got '" + law + "'");
  }
  springs.k0 = to_vector(k0, "k0");
  if (!d_y.is_none()) springs.d_y = to_vector(d_y, "d_y");
  springs.alpha = alpha;
  springs.bw_n = bw_n;
  springs.bw_beta = bw_beta;
  springs.bw_gamma = bw_gamma;
  return std::make_unique<HystereticStepper>(
      to_matrix(M, "M", "(n, n)"), to_matrix(C, "C", "(n, n)"), to_matrix(K_lin, "K_lin", "(n, n)"),
      to_matrix(T, "T", "(n_springs, n)"), to_vector(masses, "masses"), std::move(springs), dt, n_substeps, tol,
      max_iter);
}

// [u; v; a_rel] (3 n) into out; True when every substep converged.
bool hysteretic_step_into(HystereticStepper& stepper, double a_start, double a_end, py::handle out) {
  const Eigen::Index n = stepper.n_dofs();
  double* y = output_vector(out, 3 * n, "out");
  const bool ok = stepper.step(a_start, a_end) == rtdsst::StepStatus::ok;
  Eigen::Map<Eigen::VectorXd>(y, n) = stepper.displacement();
  Eigen::Map<Eigen::VectorXd>(y + n, n) = stepper.velocity();
  Eigen::Map<Eigen::VectorXd>(y + 2 * n, n) = stepper.relative_acceleration();
  return ok;
}

const char* const kHystereticDoc = R"doc(
One sample of a hysteretic multi-DOF structure on a moving base (Newmark-Newton).

``M a + C v + K_lin u + T^T f_s(T u) = -masses a_g``, average-acceleration Newmark on
``n_substeps`` substeps per sample (the base acceleration linear over the sample),
Newton with the consistent tangent, springs of one law: ``"linear"``, ``"bilinear"``
(kinematic hardening, post-yield ratio ``alpha``) or ``"bouc-wen"`` (backward Euler;
``bw_n``, ``bw_beta``, ``bw_gamma``). The algorithm of
:class:`rtdsst.sim.newmark.NewmarkNewton` with :mod:`rtdsst.models.hysteresis`, in C++.

``step_into(a_start, a_end, out)`` writes [u; v; a] (relative to the base) and returns
False if a substep's Newton did not converge in ``max_iter`` iterations (the state is
then that of the last converged substep; ``last_correction`` says by how much). It
allocates nothing and raises nothing once ``out`` is valid.

Parameters
----------
M, C, K_lin : array_like, shape (n, n)
    Mass [kg], damping [N s/m] and linear stiffness [N/m] matrices.
T : array_like, shape (n_springs, n)
    Maps the DOFs' displacements to the springs' deformations.
masses : array_like, shape (n,)
    The masses the base acceleration loads (``-masses a_g``) [kg].
law : {'linear', 'bilinear', 'bouc-wen'}
    The springs' law.
k0 : array_like, shape (n_springs,)
    Initial (elastic) stiffness of each spring [N/m].
d_y : array_like, shape (n_springs,), or None
    Yield deformation of each spring [m] (None: the linear law).
alpha : float
    Post-yield stiffness / k0.
bw_n, bw_beta, bw_gamma : float
    Bouc-Wen shape parameters (:class:`rtdsst.models.hysteresis.HystereticSprings`).
dt : float
    Sample time [s], > 0.
n_substeps : int
    Newmark substeps per sample, >= 1.
tol : float
    Newton converges when its correction is below ``tol`` times the larger of the
    smallest yield deformation and the largest current displacement.
max_iter : int
    Newton iterations per substep before ``step_into`` returns False.
)doc";

const char* const kGovernorDoc = R"doc(
Clip acceleration commands so that the commanded motion stays viable.

The command is an acceleration held over each sample; its double integral is the
commanded velocity and displacement. ``step`` clips each command to the range that
keeps |acceleration| <= ``acceleration``, |velocity| <= ``velocity`` and leaves the
commanded state able to brake at the acceleration limit before the stroke end (see
:mod:`rtdsst.table.limits` for why this bounds the true platen). A non-finite
command becomes 0 (counted in ``n_invalid``).

Parameters
----------
stroke, velocity, acceleration : float
    Limits on the commanded |displacement| [m], |velocity| [m/s] and |acceleration|
    [m/s^2], each > 0 (already divided by the table's ||g||_1 by the caller).
dt : float
    Sample time [s], > 0.

Raises
------
rtdsst.errors.ModelError
    A limit or dt that is not a positive number.

Notes
-----
``stroke`` reads back the stroke used: reduced by acceleration dt^2 / 2 (the
position may overshoot a sample's end points by that much inside it), to no less
than half the given one. The counters (``n_limited`` and the per-reason ones) count
the samples whose command was changed; one sample may count for several reasons.
)doc";

const char* const kPlantDoc = R"doc(
One sample of an emulated plant in one call: governor, pure delay, state-space step.

Parameters
----------
kernel : StateSpaceKernel
    Inputs (u_old, u_new): the governed command before and after the fractional
    part of the delay; its first output is the platen acceleration. Copied: the
    plant steps its own state.
governor : CommandGovernor or None
    Shared with the caller (its counters and commanded state stay readable there).
    None: no limits (a non-finite command becomes 0).
delay_samples : int
    Whole samples of pure delay, >= 0.
quantization : float
    Sensor LSB on the first output [m/s^2]; 0: none.
noisy : bool
    ``step`` adds its ``noise`` argument to the first output before quantising it
    (the caller draws the noise, so its random stream stays the caller's).
)doc";

const char* const kClassDoc = R"doc(
Discrete-time linear state-space model stepped in C++ (Eigen).

    y_k     = Cd x_k + Dd u_k
    x_{k+1} = Ad x_k + Bd u_k

Built from continuous-time matrices by exact zero- or first-order-hold
discretisation (matrix exponential of the augmented matrix, with the
conventions of ``scipy.signal.cont2discrete``, so results equal
``cont2discrete`` + ``dlsim``), or from discrete matrices with
:meth:`from_discrete`. Everything is validated once here; :meth:`step_into`
then allocates nothing and :meth:`run` releases the GIL.

Parameters
----------
A : array_like, shape (n_states, n_states)
    State matrix [1/s].
B : array_like, shape (n_states, n_inputs)
    Input matrix.
C : array_like, shape (n_outputs, n_states)
    Output matrix.
D : array_like, shape (n_outputs, n_inputs), or None
    Direct feedthrough (None: zero).
dt : float
    Sample time [s], finite and > 0.
method : {'zoh', 'foh'}
    Input hold between samples. With 'foh' the state is scipy's
    ``xi_k = x(t_k) - Gamma2 u_k`` and ``Dd = D + C Gamma2``.
on_unstable : {'warn', 'raise'}
    What to do if the spectral radius of Ad is >= 1: emit
    :class:`UnstableSystemWarning`, or raise ``ModelError``.
modal : bool or None
    None: use the O(n) block path if A is block-diagonal with 1x1/2x2
    blocks (modal coordinates, any state order), else the dense path.
    True: require the block path (``ModelError`` otherwise). False: dense.
diagonalize : bool
    If True and A is not already block-diagonal, step in real modal
    coordinates z = T^-1 x (T: real pseudo-eigenvectors of Ad), O(n) per
    step instead of O(n^2). Outputs equal the dense path up to round-off;
    ``state``, ``reset`` and ``Ad``... stay in the original coordinates.
    ``ModelError`` if T is ill-conditioned (condition number > 1e6).

Raises
------
rtdsst.errors.ModelError
    (a ``ValueError``) if a matrix has the wrong shape or non-finite
    entries, dt is not > 0, method is unknown, or the system is unstable
    and ``on_unstable='raise'``.

Notes
-----
Not for concurrent use of ONE instance from several threads (use one
instance per thread; touching an instance while its run() is working in
another thread raises RuntimeError). Different instances are independent.
)doc";

// ---- SDOF recurrence (response spectra) ----------------------------------------------------
// The caller (rtdsst.motion.spectrum) has checked the periods and damping; here only the shapes.
using CoefficientMap = Eigen::Map<const Eigen::Array<double, 8, Eigen::Dynamic, Eigen::RowMajor>>;

CoefficientMap coefficient_map(const DoubleArray& coefficients, Index n_oscillators) {
  if (coefficients.ndim() != 2 || coefficients.shape(0) != 8 || coefficients.shape(1) != n_oscillators) {
    throw std::invalid_argument("coefficients must have shape (8, " + std::to_string(n_oscillators) +
                                "); got " + shape_of(coefficients));
  }
  return CoefficientMap(coefficients.data(), 8, n_oscillators);
}

void require_vector(const DoubleArray& array, const char* name) {
  if (array.ndim() != 1) throw std::invalid_argument(std::string(name) + " must be 1-D; got " + shape_of(array));
}

py::tuple sdof_histories_py(const DoubleArray& p, const DoubleArray& coefficients) {
  require_vector(p, "p");
  const Index m = coefficients.ndim() == 2 ? coefficients.shape(1) : 0;
  const Eigen::Array<double, 8, Eigen::Dynamic> k = coefficient_map(coefficients, m);
  const Index n = p.shape(0);
  py::array_t<double> u({n, m}), v({n, m});
  {
    py::gil_scoped_release release;
    rtdsst::sdof_histories(k, p.data(), n, u.mutable_data(), v.mutable_data());
  }
  return py::make_tuple(u, v);
}

py::tuple sdof_peaks_py(const DoubleArray& p, const DoubleArray& coefficients, const DoubleArray& cv,
                        const DoubleArray& ck, bool absolute) {
  require_vector(p, "p");
  require_vector(cv, "cv");
  require_vector(ck, "ck");
  const Index m = cv.shape(0);
  if (ck.shape(0) != m) throw std::invalid_argument("cv and ck must have the same length");
  const Eigen::Array<double, 8, Eigen::Dynamic> k = coefficient_map(coefficients, m);
  py::array_t<double> sd(m);
  py::object sa = py::none();
  double* sa_data = nullptr;
  if (absolute) {
    py::array_t<double> out(m);
    sa_data = out.mutable_data();
    sa = out;
  }
  {
    py::gil_scoped_release release;
    rtdsst::sdof_peaks(k, p.data(), p.shape(0), cv.data(), ck.data(), sd.mutable_data(), sa_data);
  }
  return py::make_tuple(sd, sa);
}

}  // namespace

PYBIND11_MODULE(_soil_kernel, module) {
  module.doc() = "C++ state-space kernel of the soil substructure (see rtdsst.kernel).";

  py::object warning_base = py::reinterpret_borrow<py::object>(PyExc_RuntimeWarning);
  py::object warning = py::reinterpret_steal<py::object>(PyErr_NewExceptionWithDoc(
      "rtdsst._soil_kernel.UnstableSystemWarning",
      "The discrete system has spectral radius >= 1: its response does not decay.",
      warning_base.ptr(), nullptr));
  if (!warning) throw py::error_already_set();
  module.attr("UnstableSystemWarning") = warning;

  py::register_exception_translator(&translate_model_error);

  module.def("sdof_histories", &sdof_histories_py, py::arg("p"), py::arg("coefficients"),
             "SDOF histories from rest under p = -a_g: (u, v), each (n, P) [m, m/s]; ``coefficients`` (8, P): "
             "the recurrence's a, b, c, d, a', b', c', d' (rtdsst.motion.spectrum.recurrence_coefficients).");
  module.def("sdof_peaks", &sdof_peaks_py, py::arg("p"), py::arg("coefficients"), py::arg("cv"), py::arg("ck"),
             py::arg("absolute"),
             "Peaks of the same histories: (max |u|, max |cv v + ck u| and |p[0]|, or None unless ``absolute``).");

  py::class_<PyKernel>(module, "StateSpaceKernel", kClassDoc)
      .def(py::init(&make_continuous), py::arg("A"), py::arg("B"), py::arg("C"), py::arg("D"),
           py::arg("dt"), py::arg("method") = "zoh", py::kw_only(),
           py::arg("on_unstable") = "warn", py::arg("modal") = py::none(),
           py::arg("diagonalize") = false,
           "Discretise continuous (A, B, C, D) with sample time dt [s]; see the class docstring.")
      .def_static("from_discrete", &make_discrete, py::arg("Ad"), py::arg("Bd"), py::arg("Cd"),
                  py::arg("Dd"), py::arg("dt"), py::kw_only(), py::arg("on_unstable") = "warn",
                  py::arg("modal") = py::none(), py::arg("diagonalize") = false,
                  R"doc(Kernel from discrete matrices used as given.

Parameters
----------
Ad, Bd, Cd, Dd : array_like
    Discrete matrices, shapes (n, n), (n, m), (p, n), (p, m); Dd may be None.
dt : float
    Sample time [s] they belong to, > 0.
on_unstable, modal, diagonalize
    As for the constructor (the block pattern is read from Ad's exact zeros).

Returns
-------
StateSpaceKernel
    With ``method == 'discrete'``.
)doc")
      .def("step", &step, py::arg("u"),
           R"doc(Advance one sample: return y = Cd x + Dd u, then set x = Ad x + Bd u.

Parameters
----------
u : array_like, shape (n_inputs,)
    Input at this sample (a float is accepted if n_inputs == 1). Must be finite.

Returns
-------
numpy.ndarray, shape (n_outputs,)
    Output at this sample (a new array; use step_into to avoid it).

Raises
------
ValueError
    Wrong shape, non-numeric or non-finite u (the state is left unchanged).
)doc")
      .def("step_into", &step_into, py::arg("u"), py::arg("y_out"),
           R"doc(Like step, but write the output into y_out: allocation-free for the real-time loop.

Parameters
----------
u : array_like, shape (n_inputs,)
    Input at this sample; a C-contiguous float64 array is used without a copy.
y_out : numpy.ndarray, shape (n_outputs,)
    Writeable C-contiguous float64 array that receives the output.

Raises
------
ValueError
    Wrong shape/dtype/layout of u or y_out, or non-finite u (state unchanged).
)doc")
      .def("run", &run, py::arg("U"),
           R"doc(Advance len(U) samples in one call (GIL released while stepping).

Parameters
----------
U : array_like, shape (n_steps, n_inputs)
    One input row per sample (1-D allowed if n_inputs == 1). Must be finite.

Returns
-------
numpy.ndarray, shape (n_steps, n_outputs)
    Outputs; the state ends after the last sample, exactly as repeated step().

Raises
------
ValueError
    Wrong shape, non-numeric or non-finite U (checked before any step).
KeyboardInterrupt
    On Ctrl-C; the state is then the one after the last completed block of
    65536 samples.

Notes
-----
A C-contiguous float64 U is read in place while the GIL is released: do not
modify it from another thread during the call.
)doc")
      .def("reset", &reset, py::arg("x0") = py::none(),
           R"doc(Set the state to x0 (shape (n_states,)), or to zero if x0 is None.)doc")
      .def_property(
          "state",
          [](PyKernel& kernel) {
            require_idle(kernel);
            const Eigen::VectorXd x = kernel.core.state();
            py::array_t<double> out(x.size());
            Eigen::Map<Eigen::VectorXd>(out.mutable_data(), x.size()) = x;
            return out;
          },
          [](PyKernel& kernel, py::handle x) { set_state(kernel, x, "state"); },
          "Copy of the state x_k, shape (n_states,); assigning copies the values in "
          "(same checks as reset). With method 'foh' it is xi_k = x(t_k) - Gamma2 u_k.")
      .def_property_readonly("n_states", [](const PyKernel& k) { return k.core.n_states(); },
                             "Number of states.")
      .def_property_readonly("n_inputs", [](const PyKernel& k) { return k.core.n_inputs(); },
                             "Number of inputs.")
      .def_property_readonly("n_outputs", [](const PyKernel& k) { return k.core.n_outputs(); },
                             "Number of outputs.")
      .def_property_readonly("dt", [](const PyKernel& k) { return k.core.dt(); },
                             "Sample time [s].")
      .def_property_readonly(
          "method", [](const PyKernel& k) { return rtdsst::hold_method_name(k.core.method()); },
          "'zoh', 'foh' or 'discrete' (built by from_discrete).")
      .def_property_readonly("modal", [](const PyKernel& k) { return k.core.is_modal(); },
                             "True if the O(n) block-diagonal step path is used.")
      .def_property_readonly(
          "diagonalized", [](const PyKernel& k) { return k.core.is_diagonalized(); },
          "True if the kernel steps in modal coordinates (diagonalize=True took effect).")
      .def_property_readonly(
          "modal_condition", [](const PyKernel& k) { return k.core.modal_condition(); },
          "Condition number of the modal basis T (1.0 if not diagonalized).")
      .def_property_readonly("spectral_radius",
                             [](const PyKernel& k) { return k.core.spectral_radius(); },
                             "max |eigenvalue of Ad|; < 1 for a stable discrete system.")
      .def_property_readonly("Ad", [](const PyKernel& k) { return readonly_copy(k.core.Ad()); },
                             "Read-only copy of the discrete state matrix, (n_states, n_states).")
      .def_property_readonly("Bd", [](const PyKernel& k) { return readonly_copy(k.core.Bd()); },
                             "Read-only copy of the discrete input matrix, (n_states, n_inputs).")
      .def_property_readonly("Cd", [](const PyKernel& k) { return readonly_copy(k.core.Cd()); },
                             "Read-only copy of the output matrix, (n_outputs, n_states).")
      .def_property_readonly("Dd", [](const PyKernel& k) { return readonly_copy(k.core.Dd()); },
                             "Read-only copy of the feedthrough matrix, (n_outputs, n_inputs).")
      .def("__repr__", [](const PyKernel& k) {
        std::ostringstream text;
        text.precision(6);
        text << "StateSpaceKernel(n_states=" << k.core.n_states()
             << ", n_inputs=" << k.core.n_inputs() << ", n_outputs=" << k.core.n_outputs()
             << ", dt=" << k.core.dt() << ", method='" << rtdsst::hold_method_name(k.core.method())
             << "', modal=" << (k.core.is_modal() ? "True" : "False")
             << ", diagonalized=" << (k.core.is_diagonalized() ? "True" : "False")
             << ", spectral_radius=" << k.core.spectral_radius() << ")";
        return text.str();
      });

  py::class_<CommandGovernor, std::shared_ptr<CommandGovernor>>(module, "CommandGovernor", kGovernorDoc)
      .def(py::init<double, double, double, double>(), py::arg("stroke"), py::arg("velocity"),
           py::arg("acceleration"), py::arg("dt"))
      .def("step", &CommandGovernor::step, py::arg("command"),
           "Return the limited command [m/s^2] and advance the commanded kinematics.")
      .def("reset", &CommandGovernor::reset, "At rest, counters cleared.")
      .def_property_readonly("stroke", &CommandGovernor::stroke, "Stroke used [m] (see Notes).")
      .def_property_readonly("velocity", &CommandGovernor::velocity, "Velocity limit [m/s].")
      .def_property_readonly("acceleration", &CommandGovernor::acceleration, "Acceleration limit [m/s^2].")
      .def_property_readonly("dt", &CommandGovernor::dt, "Sample time [s].")
      .def_property_readonly("displacement_command", &CommandGovernor::displacement_command,
                             "Commanded displacement after the last step [m].")
      .def_property_readonly("velocity_command", &CommandGovernor::velocity_command,
                             "Commanded velocity after the last step [m/s].")
      .def_property_readonly("last_limited", &CommandGovernor::last_limited,
                             "Whether the last command was changed.")
      .def_property_readonly("n_limited", [](const CommandGovernor& g) { return g.counts().limited; })
      .def_property_readonly("n_limited_acceleration",
                             [](const CommandGovernor& g) { return g.counts().acceleration; })
      .def_property_readonly("n_limited_velocity", [](const CommandGovernor& g) { return g.counts().velocity; })
      .def_property_readonly("n_limited_stroke", [](const CommandGovernor& g) { return g.counts().stroke; })
      .def_property_readonly("n_invalid", [](const CommandGovernor& g) { return g.counts().invalid; })
      .def("__repr__", [](const CommandGovernor& g) {
        std::ostringstream text;
        text.precision(6);
        text << "CommandGovernor(stroke=" << g.stroke() << ", velocity=" << g.velocity()
             << ", acceleration=" << g.acceleration() << ", dt=" << g.dt() << ")";
        return text.str();
      });

  py::class_<HystereticStepper>(module, "HystereticStepper", kHystereticDoc)
      .def(py::init(&make_hysteretic), py::arg("M"), py::arg("C"), py::arg("K_lin"), py::arg("T"),
           py::arg("masses"), py::arg("law"), py::arg("k0"), py::arg("d_y"), py::arg("alpha") = 0.05,
           py::arg("bw_n") = 2.0, py::arg("bw_beta") = 0.5, py::arg("bw_gamma") = 0.5, py::kw_only(), py::arg("dt"),
           py::arg("n_substeps"), py::arg("tol") = 1e-10, py::arg("max_iter") = 30)
      .def("step_into", &hysteretic_step_into, py::arg("a_start"), py::arg("a_end"), py::arg("out"),
           "Advance one sample; write [u; v; a_rel] (3 n_dofs) to ``out``; False: no convergence.")
      .def("reset", &HystereticStepper::reset, "At rest, springs virgin and unloaded.")
      .def_property_readonly("n_dofs", &HystereticStepper::n_dofs)
      .def_property_readonly("n_substeps", &HystereticStepper::n_substeps)
      .def_property_readonly("dt", &HystereticStepper::dt)
      .def_property_readonly("last_correction", &HystereticStepper::last_correction,
                             "Largest Newton correction of the substep that failed [m] (0 after success).");

  py::class_<PlantStep>(module, "PlantStep", kPlantDoc)
      .def(py::init(&make_plant), py::arg("kernel"), py::arg("governor"), py::arg("delay_samples"),
           py::arg("quantization"), py::arg("noisy") = false)
      .def("step", &plant_step, py::arg("command"), py::arg("out"), py::arg("noise") = 0.0,
           "Apply ``command`` [m/s^2] over one sample; write n_outputs values to ``out`` (float64); "
           "``noise`` [m/s^2] is added to the first output when the plant is noisy.")
      .def("reset", &PlantStep::reset, "At rest: state, delay line, last values (not the governor).")
      .def_property_readonly("n_outputs", &PlantStep::n_outputs)
      .def_property_readonly("applied_command", &PlantStep::applied_command,
                             "The last command after the governor, before the delay [m/s^2].")
      .def_property_readonly("true_acceleration", &PlantStep::true_acceleration,
                             "The first output of the last step before quantisation [m/s^2].")
      .def_property_readonly("governor", &PlantStep::governor)
      .def_property_readonly("delay_samples", &PlantStep::delay_samples)
      .def_property_readonly("quantization", &PlantStep::quantization)
      .def_property_readonly("noisy", &PlantStep::noisy);
}
