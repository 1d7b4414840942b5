// Unit tests of the soil kernel core (no external framework; run by ctest).
//
// References are analytic (closed-form exponentials and responses), never the
// kernel's own output, except where two paths of the kernel must agree.
#include <Eigen/Core>
#include <Eigen/QR>
#include <cmath>
#include <cstdio>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "rtdsst/soil_kernel/errors.hpp"
#include "rtdsst/soil_kernel/command_governor.hpp"
#include "rtdsst/soil_kernel/hysteretic_stepper.hpp"
#include "rtdsst/soil_kernel/plant_step.hpp"
#include "rtdsst/soil_kernel/state_space_kernel.hpp"

using Eigen::MatrixXd;
using Eigen::VectorXd;
using rtdsst::HoldMethod;
using rtdsst::KernelOptions;
using rtdsst::ModalMode;
using rtdsst::StateSpaceKernel;

namespace {

int g_failures = 0;

void check(bool condition, const std::string& what, int line) {
  if (!condition) {
    ++g_failures;
    std::printf("  FAILED (line %d): %s\n", line, what.c_str());
  }
}
#define CHECK(cond) check((cond), #cond, __LINE__)

bool close(double a, double b, double rel, double abs_floor = 1e-300) {
  return std::abs(a - b) <= rel * std::max({std::abs(a), std::abs(b), abs_floor});
}

template <class Exception>
bool throws(const std::function<void()>& action) {
  try {
    action();
  } catch (const Exception&) {
    return true;
  } catch (...) {
    return false;
  }
  return false;
}

MatrixXd scalar(double value) { return MatrixXd::Constant(1, 1, value); }

// x' = a x + b u, y = c x + d u: Ad = e^{a dt}, Bd = (e^{a dt} - 1) b / a.
void test_scalar_zoh() {
  const double a = -2.0, b = 3.0, c = 0.5, d = 0.1, dt = 0.01;
  auto k = StateSpaceKernel::from_continuous(scalar(a), scalar(b), scalar(c), scalar(d), dt,
                                             HoldMethod::zoh);
  CHECK(close(k.Ad()(0, 0), std::exp(a * dt), 1e-14));
  CHECK(close(k.Bd()(0, 0), (std::exp(a * dt) - 1.0) * b / a, 1e-13));
  CHECK(k.Cd()(0, 0) == c && k.Dd()(0, 0) == d);
  // Held unit step: y(t) = c b (e^{a t} - 1) / a + d, exact at every sample.
  double u = 1.0, y = 0.0;
  for (int i = 0; i < 500; ++i) {
    k.step(&u, &y);
    const double t = i * dt;
    CHECK(close(y, c * b * (std::exp(a * t) - 1.0) / a + d, 1e-12));
  }
}

// FOH is exact for piecewise-linear input: for u = t, x(0) = 0,
// x(t) = (b / alpha) (t - (1 - e^{-alpha t}) / alpha) with a = -alpha.
void test_scalar_foh_ramp() {
  const double alpha = 3.0, b = 2.0, c = 1.5, d = -0.4, dt = 0.02;
  auto k = StateSpaceKernel::from_continuous(scalar(-alpha), scalar(b), scalar(c), scalar(d), dt,
                                             HoldMethod::foh);
  for (int i = 0; i < 300; ++i) {
    const double t = i * dt;
    double u = t, y = 0.0;
    k.step(&u, &y);
    const double x = b / alpha * (t - (1.0 - std::exp(-alpha * t)) / alpha);
    CHECK(close(y, c * x + d * t, 1e-11, 1e-12));
  }
}

// Damped oscillator: e^{At} = e^{-zeta w t} [cos(wd t) I + sin(wd t)/wd (A + zeta w I)].
void test_oscillator_exponential() {
  const double w = 2.0 * M_PI * 2.35, zeta = 0.05, dt = 0.001;
  const double wd = w * std::sqrt(1.0 - zeta * zeta);
  MatrixXd A(2, 2);
  A << 0.0, 1.0, -w * w, -2.0 * zeta * w;
  MatrixXd B(2, 1), C(1, 2), D(1, 1);
  B << 0.0, 1.0;
  C << 1.0, 0.0;
  D << 0.0;
  auto k = StateSpaceKernel::from_continuous(A, B, C, D, dt, HoldMethod::zoh);
  const MatrixXd expected = std::exp(-zeta * w * dt) *
      (std::cos(wd * dt) * MatrixXd::Identity(2, 2) +
       std::sin(wd * dt) / wd * (A + zeta * w * MatrixXd::Identity(2, 2)));
  CHECK((k.Ad() - expected).norm() <= 1e-13 * expected.norm());
  CHECK(close(k.spectral_radius(), std::exp(-zeta * w * dt), 1e-12));
  CHECK(k.is_modal());  // a single 2x2 block
}

// A soil-like modal model in [q; qdot] order, with dense B, C, D.
struct ModalModel {
  MatrixXd A, B, C, D;
};

ModalModel modal_model(int modes, int inputs, int outputs, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  const int n = 2 * modes;
  ModalModel m{MatrixXd::Zero(n, n), MatrixXd(n, inputs), MatrixXd(outputs, n),
               MatrixXd(outputs, inputs)};
  for (int i = 0; i < modes; ++i) {
    const double w = 2.0 * M_PI * (1.8 + 1.3 * i);
    m.A(i, modes + i) = 1.0;
    m.A(modes + i, i) = -w * w;
    m.A(modes + i, modes + i) = -2.0 * 0.05 * w;
  }
  for (int i = 0; i < m.B.size(); ++i) m.B.data()[i] = uniform(rng);
  for (int i = 0; i < m.C.size(); ++i) m.C.data()[i] = 100.0 * uniform(rng);
  for (int i = 0; i < m.D.size(); ++i) m.D.data()[i] = uniform(rng);
  return m;
}

void test_modal_matches_dense() {
  for (HoldMethod method : {HoldMethod::zoh, HoldMethod::foh}) {
    const ModalModel m = modal_model(30, 3, 2, 7);
    auto modal = StateSpaceKernel::from_continuous(m.A, m.B, m.C, m.D, 0.001, method);
    auto dense = StateSpaceKernel::from_continuous(m.A, m.B, m.C, m.D, 0.001, method,
                                                   KernelOptions{ModalMode::dense, true});
    CHECK(modal.is_modal());
    CHECK(!dense.is_modal());
    CHECK(close(modal.spectral_radius(), dense.spectral_radius(), 1e-12));
    std::mt19937 rng(3);
    std::normal_distribution<double> normal;
    double worst = 0.0, scale = 0.0;
    for (int i = 0; i < 3000; ++i) {
      double u[3] = {normal(rng), normal(rng), normal(rng)}, y1[2], y2[2];
      modal.step(u, y1);
      dense.step(u, y2);
      for (int j = 0; j < 2; ++j) {
        worst = std::max(worst, std::abs(y1[j] - y2[j]));
        scale = std::max(scale, std::abs(y2[j]));
      }
    }
    CHECK(worst <= 1e-12 * scale);
  }
}

// A modal model seen in a random orthogonal basis: dense A, same input-output behaviour.
void test_diagonalized_matches_dense() {
  ModalModel m = modal_model(12, 3, 2, 13);
  std::mt19937 rng(17);
  std::normal_distribution<double> normal;
  MatrixXd random(m.A.rows(), m.A.cols());
  for (int i = 0; i < random.size(); ++i) random.data()[i] = normal(rng);
  const MatrixXd Q = random.householderQr().householderQ();
  const MatrixXd A = Q * m.A * Q.transpose(), B = Q * m.B, C = m.C * Q.transpose();
  for (HoldMethod method : {HoldMethod::zoh, HoldMethod::foh}) {
    KernelOptions transform;
    transform.diagonalize = true;
    auto modal = StateSpaceKernel::from_continuous(A, B, C, m.D, 0.001, method, transform);
    auto dense = StateSpaceKernel::from_continuous(A, B, C, m.D, 0.001, method);
    CHECK(!dense.is_modal());
    CHECK(modal.is_modal() && modal.is_diagonalized());
    CHECK(modal.modal_condition() >= 1.0 && modal.modal_condition() < 1e3);
    CHECK(close(modal.spectral_radius(), dense.spectral_radius(), 1e-12));
    VectorXd x0 = VectorXd::LinSpaced(A.rows(), -1.0, 1.0);
    modal.set_state(x0);
    dense.set_state(x0);
    CHECK((modal.state() - x0).norm() <= 1e-13 * x0.norm());
    double worst = 0.0, scale = 0.0;
    for (int i = 0; i < 2000; ++i) {
      double u[3] = {normal(rng), normal(rng), normal(rng)}, y1[2], y2[2];
      modal.step(u, y1);
      dense.step(u, y2);
      for (int j = 0; j < 2; ++j) {
        worst = std::max(worst, std::abs(y1[j] - y2[j]));
        scale = std::max(scale, std::abs(y2[j]));
      }
    }
    CHECK(worst <= 1e-11 * scale);
    CHECK((modal.state() - dense.state()).norm() <= 1e-11 * dense.state().norm());
    Eigen::internal::set_is_malloc_allowed(false);
    double u[3] = {1.0, 0.0, -1.0}, y[2];
    modal.step(u, y);
    Eigen::internal::set_is_malloc_allowed(true);
  }
  // A defective matrix (Jordan block) has no modal basis: refused.
  MatrixXd jordan(3, 3);  // (a 2x2 one would simply be a block)
  jordan << 0.5, 1.0, 0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.5;
  KernelOptions transform;
  transform.diagonalize = true;
  CHECK(throws<rtdsst::ModelInvalid>([&] {
    StateSpaceKernel::from_discrete(jordan, MatrixXd::Ones(3, 1), MatrixXd::Ones(1, 3),
                                    MatrixXd::Zero(1, 1), 0.01, transform);
  }));
}

void test_block_detection() {
  MatrixXd coupled = MatrixXd::Identity(3, 3) * 0.5;
  coupled(0, 1) = 0.1;
  coupled(1, 2) = 0.1;  // states 0-1-2 coupled: not modal
  MatrixXd B = MatrixXd::Ones(3, 1), C = MatrixXd::Ones(1, 3), D = MatrixXd::Zero(1, 1);
  auto automatic = StateSpaceKernel::from_discrete(coupled, B, C, D, 0.01);
  CHECK(!automatic.is_modal());
  CHECK(throws<rtdsst::ModelInvalid>([&] {
    StateSpaceKernel::from_discrete(coupled, B, C, D, 0.01, KernelOptions{ModalMode::required, true});
  }));
  MatrixXd diagonal = MatrixXd::Zero(3, 3);
  diagonal.diagonal() << 0.5, -0.9, 0.2;
  auto diag = StateSpaceKernel::from_discrete(diagonal, B, C, D, 0.01);
  CHECK(diag.is_modal());
  CHECK(close(diag.spectral_radius(), 0.9, 1e-15));
}

void test_no_heap_in_step() {
  const ModalModel m = modal_model(20, 3, 2, 11);
  auto modal = StateSpaceKernel::from_continuous(m.A, m.B, m.C, m.D, 0.001, HoldMethod::foh);
  auto dense = StateSpaceKernel::from_continuous(m.A, m.B, m.C, m.D, 0.001, HoldMethod::zoh,
                                                 KernelOptions{ModalMode::dense, true});
  std::vector<double> U(3 * 100, 0.25), Y(2 * 100);
  double u[3] = {1.0, -2.0, 0.5}, y[2];
  // With EIGEN_RUNTIME_NO_MALLOC and asserts on, any Eigen heap allocation aborts here.
  Eigen::internal::set_is_malloc_allowed(false);
  for (int i = 0; i < 10; ++i) {
    modal.step(u, y);
    dense.step(u, y);
  }
  modal.run(U.data(), 100, Y.data());
  dense.run(U.data(), 100, Y.data());
  modal.reset();
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(std::isfinite(y[0]) && std::isfinite(Y.back()));
}

void test_aliasing_and_run() {
  const ModalModel m = modal_model(4, 2, 2, 5);
  auto a = StateSpaceKernel::from_continuous(m.A, m.B, m.C, m.D, 0.002, HoldMethod::zoh);
  auto b = StateSpaceKernel::from_continuous(m.A, m.B, m.C, m.D, 0.002, HoldMethod::zoh);
  bool same = true;
  for (int i = 0; i < 50; ++i) {
    double u[2] = {std::sin(0.1 * i), 1.0}, y[2];
    a.step(u, y);
    double inout[2] = {u[0], u[1]};
    b.step(inout, inout);  // output written over the input buffer
    same = same && y[0] == inout[0] && y[1] == inout[1];
  }
  CHECK(same);
  CHECK(a.state() == b.state());
}

void test_validation() {
  const MatrixXd A = -MatrixXd::Identity(2, 2), B = MatrixXd::Ones(2, 1);
  const MatrixXd C = MatrixXd::Ones(1, 2), D = MatrixXd::Zero(1, 1);
  using rtdsst::ModelInvalid;
  auto make = [](const MatrixXd& a, const MatrixXd& b, const MatrixXd& c, const MatrixXd& d,
                 double dt) { StateSpaceKernel::from_continuous(a, b, c, d, dt, HoldMethod::zoh); };
  CHECK(throws<ModelInvalid>([&] { make(MatrixXd::Ones(2, 3), B, C, D, 0.01); }));
  CHECK(throws<ModelInvalid>([&] { make(MatrixXd(0, 0), MatrixXd(0, 1), MatrixXd(1, 0), D, 0.01); }));
  CHECK(throws<ModelInvalid>([&] { make(A, MatrixXd::Ones(3, 1), C, D, 0.01); }));
  CHECK(throws<ModelInvalid>([&] { make(A, B, MatrixXd::Ones(1, 3), D, 0.01); }));
  CHECK(throws<ModelInvalid>([&] { make(A, B, C, MatrixXd::Zero(2, 1), 0.01); }));
  MatrixXd nan_a = A;
  nan_a(1, 0) = std::nan("");
  CHECK(throws<ModelInvalid>([&] { make(nan_a, B, C, D, 0.01); }));
  CHECK(throws<ModelInvalid>([&] { make(A, B, C, D, 0.0); }));
  CHECK(throws<ModelInvalid>([&] { make(A, B, C, D, -0.01); }));
  CHECK(throws<ModelInvalid>([&] { make(A, B, C, D, std::nan("")); }));
  CHECK(throws<ModelInvalid>([&] { make(A, B, C, D, INFINITY); }));
  // Unstable: refused when asked, accepted (and reported) otherwise.
  const KernelOptions strict{ModalMode::automatic, false};
  CHECK(throws<ModelInvalid>([&] {
    StateSpaceKernel::from_continuous(MatrixXd::Identity(2, 2), B, C, D, 0.01, HoldMethod::zoh, strict);
  }));
  auto unstable = StateSpaceKernel::from_continuous(MatrixXd::Identity(2, 2), B, C, D, 0.01,
                                                    HoldMethod::zoh);
  CHECK(close(unstable.spectral_radius(), std::exp(0.01), 1e-14));
  CHECK(throws<ModelInvalid>([&] { make(1e6 * MatrixXd::Identity(2, 2), B, C, D, 10.0); }));
  CHECK(throws<ModelInvalid>([&] { rtdsst::parse_hold_method("tustin"); }));
  // State checks.
  auto k = StateSpaceKernel::from_continuous(A, B, C, D, 0.01, HoldMethod::zoh);
  CHECK(throws<rtdsst::ArgumentInvalid>([&] { k.set_state(VectorXd::Ones(3)); }));
  CHECK(throws<rtdsst::ArgumentInvalid>([&] { k.set_state(VectorXd::Constant(2, NAN)); }));
  VectorXd x0(2);
  x0 << 1.0, -2.0;
  k.set_state(x0);
  CHECK(k.state() == x0);
  k.reset();
  CHECK(k.state().isZero(0.0));
}

}  // namespace

// Pure delay of 2.4 samples through a pass-through kernel (y = u_new, then u_old), with and
// without the governor; the step allocates nothing.
void test_plant_step_delay_and_governor() {
  Eigen::MatrixXd Ad = Eigen::MatrixXd::Zero(1, 1), Bd = Eigen::MatrixXd::Zero(1, 2);
  Eigen::MatrixXd Cd = Eigen::MatrixXd::Zero(2, 1), Dd(2, 2);
  Dd << 0.0, 1.0, 1.0, 0.0;
  const auto kernel = rtdsst::StateSpaceKernel::from_discrete(Ad, Bd, Cd, Dd, 0.001);
  rtdsst::PlantStep plain(kernel, nullptr, 2, 0.0);
  auto governor = std::make_shared<rtdsst::CommandGovernor>(0.2, 0.5, 10.0, 0.001);
  rtdsst::PlantStep governed(kernel, governor, 2, 0.25);
  rtdsst::PlantStep noisy(kernel, nullptr, 0, 0.0, true);
  std::vector<double> commands = {1.0, 2.0, 3.0, 50.0, std::nan(""), 4.0, 5.0, 6.0};
  double out[2];
  Eigen::internal::set_is_malloc_allowed(false);
  for (std::size_t k = 0; k < commands.size(); ++k) {
    plain.step(commands[k], out);
    const double expected_new = k >= 2 ? (std::isfinite(commands[k - 2]) ? commands[k - 2] : 0.0) : 0.0;
    const double expected_old = k >= 3 ? (std::isfinite(commands[k - 3]) ? commands[k - 3] : 0.0) : 0.0;
    CHECK(out[0] == expected_new && out[1] == expected_old);
    governed.step(commands[k], out);
    CHECK(governed.applied_command() <= 10.0);
    CHECK(out[0] == 0.25 * std::floor(governed.true_acceleration() / 0.25 + 0.5));
  }
  noisy.step(2.0, out, 0.125);
  CHECK(out[0] == 2.125 && noisy.true_acceleration() == 2.0);
  plain.step(2.0, out, 0.125);  // not noisy: the noise argument is ignored
  CHECK(out[0] == commands[commands.size() - 2]);
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(governor->counts().limited == 1 && governor->counts().invalid == 1);  // 50 clipped to 10, NaN -> 0
  CHECK(throws<rtdsst::ModelInvalid>([] { rtdsst::CommandGovernor(0.2, -1.0, 10.0, 0.001); }));
  CHECK(throws<rtdsst::ModelInvalid>([&] { rtdsst::PlantStep(kernel, nullptr, -1, 0.0); }));
}

// Undamped SDOF, linear spring, a constant base acceleration from rest: average-acceleration
// Newmark gives u_k = -(a_g / w^2) (1 - cos(w~ t_k)) exactly, w~ = (2 / h) atan(w h / 2).
void test_hysteretic_sdof_against_the_discrete_solution() {
  const double w = 2.0 * M_PI * 2.0, dt = 1e-3, a_g = 1.0;
  const int substeps = 4;
  rtdsst::SpringParams springs;
  springs.law = rtdsst::SpringLaw::linear;
  springs.k0 = VectorXd::Constant(1, w * w);
  rtdsst::HystereticStepper stepper(scalar(1.0), scalar(0.0), scalar(0.0), scalar(1.0), VectorXd::Ones(1),
                                    springs, dt, substeps);
  const double h = dt / substeps, w_num = 2.0 / h * std::atan(w * h / 2.0);
  double worst = 0.0;
  for (int k = 1; k <= 2000; ++k) {
    CHECK(stepper.step(a_g, a_g) == rtdsst::StepStatus::ok);
    const double exact = -(a_g / (w * w)) * (1.0 - std::cos(w_num * k * dt));
    worst = std::max(worst, std::abs(stepper.displacement()[0] - exact));
  }
  CHECK(worst <= 1e-9 * a_g / (w * w));
}

// Two storeys, bilinear springs past yield: step() allocates nothing; far from yield the
// bilinear law is the linear one (to round-off: its force is an increment on the last one).
void test_hysteretic_no_heap_and_elastic_range() {
  MatrixXd M = MatrixXd::Identity(2, 2) * 100.0, C = MatrixXd::Identity(2, 2) * 50.0;
  MatrixXd T(2, 2);
  T << 1.0, 0.0, -1.0, 1.0;
  rtdsst::SpringParams bilinear;
  bilinear.law = rtdsst::SpringLaw::bilinear;
  bilinear.k0 = VectorXd::Constant(2, 4.0e5);
  bilinear.d_y = VectorXd::Constant(2, 1e-3);
  rtdsst::HystereticStepper yielding(M, C, MatrixXd::Zero(2, 2), T, VectorXd::Constant(2, 100.0), bilinear, 1e-3, 5);
  rtdsst::SpringParams elastic = bilinear;
  elastic.d_y = VectorXd::Constant(2, 1e3);
  rtdsst::SpringParams linear = bilinear;
  linear.law = rtdsst::SpringLaw::linear;
  rtdsst::HystereticStepper big_yield(M, C, MatrixXd::Zero(2, 2), T, VectorXd::Constant(2, 100.0), elastic, 1e-3, 5);
  rtdsst::HystereticStepper plain(M, C, MatrixXd::Zero(2, 2), T, VectorXd::Constant(2, 100.0), linear, 1e-3, 5);
  double peak_drift = 0.0, worst = 0.0, peak_plain = 0.0;
  Eigen::internal::set_is_malloc_allowed(false);
  for (int k = 1; k <= 1000; ++k) {
    const double a0 = 8.0 * std::sin(2.0 * M_PI * 5.0 * (k - 1) * 1e-3), a1 = 8.0 * std::sin(2.0 * M_PI * 5.0 * k * 1e-3);
    CHECK(yielding.step(a0, a1) == rtdsst::StepStatus::ok);
    CHECK(big_yield.step(a0, a1) == rtdsst::StepStatus::ok);
    CHECK(plain.step(a0, a1) == rtdsst::StepStatus::ok);
    peak_drift = std::max(peak_drift, std::abs(yielding.displacement()[0]));
    worst = std::max(worst, (big_yield.displacement() - plain.displacement()).cwiseAbs().maxCoeff());
    peak_plain = std::max(peak_plain, plain.displacement().cwiseAbs().maxCoeff());
  }
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(peak_drift > 2e-3);  // well past the 1 mm yield
  CHECK(worst <= 1e-9 * peak_plain);
  CHECK(throws<rtdsst::ModelInvalid>([&] {
    rtdsst::SpringParams bad = bilinear;
    bad.d_y = VectorXd::Constant(2, -1.0);
    rtdsst::HystereticStepper s(M, C, MatrixXd::Zero(2, 2), T, VectorXd::Constant(2, 100.0), bad, 1e-3, 5);
  }));
}

int main() {
  const std::vector<std::pair<const char*, void (*)()>> tests = {
      {"scalar_zoh", test_scalar_zoh},
      {"scalar_foh_ramp", test_scalar_foh_ramp},
      {"oscillator_exponential", test_oscillator_exponential},
      {"modal_matches_dense", test_modal_matches_dense},
      {"diagonalized_matches_dense", test_diagonalized_matches_dense},
      {"block_detection", test_block_detection},
      {"no_heap_in_step", test_no_heap_in_step},
      {"aliasing_and_run", test_aliasing_and_run},
      {"validation", test_validation},
      {"plant_step_delay_and_governor", test_plant_step_delay_and_governor},
      {"hysteretic_sdof_against_the_discrete_solution", test_hysteretic_sdof_against_the_discrete_solution},
      {"hysteretic_no_heap_and_elastic_range", test_hysteretic_no_heap_and_elastic_range},
  };
  for (const auto& [name, test] : tests) {
    const int before = g_failures;
    test();
    std::printf("%s %s\n", g_failures == before ? "ok  " : "FAIL", name);
  }
  std::printf("%d failure(s)\n", g_failures);
  return g_failures == 0 ? 0 : 1;
}
