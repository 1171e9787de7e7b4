// Pinocchio's side of scripts/bench-pinocchio: FK + TCP Jacobian + CRBA + NLE (and, on a
// second line, + generalized gravity, which our model update also computes) on
// controller/urdf/moca.urdf, arm on a fixed base (7 dof: the arm's dynamics do not depend
// on the flat planar base), at the configuration of controller/benches/tick.rs's fixture,
// timed per call like that bench's sampler (20 000 calls after 2 000 warm-up calls,
// steady_clock around each, median / p99 in us). Output lines: "pinocchio <name> median
// <us> p99 <us>". Built by the script with Pinocchio's wheel headers (16-byte Eigen
// alignment, as the wheel's libraries).
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <vector>

template <class F>
static void sample(const char* name, F f) {
  const int n = 20000;
  for (int i = 0; i < n / 10; ++i) f();
  std::vector<double> t(n);
  for (int i = 0; i < n; ++i) {
    auto s = std::chrono::steady_clock::now();
    f();
    auto e = std::chrono::steady_clock::now();
    t[i] = std::chrono::duration<double, std::micro>(e - s).count();
  }
  std::sort(t.begin(), t.end());
  std::printf("pinocchio %s median %.3f p99 %.3f\n", name, t[n / 2], t[(int)(n * 0.99)]);
}

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s moca.urdf\n", argv[0]);
    return 2;
  }
  pinocchio::Model model;
  pinocchio::urdf::buildModel(argv[1], model);
  model.gravity.linear(Eigen::Vector3d(0.0, 0.0, -9.81));
  pinocchio::Data data(model);
  const auto tcp = model.getFrameId("moca_tcp");
  // controller/benches/tick.rs fixture: q_r = q[3..10], dq_r = dq[3..10].
  Eigen::VectorXd q(7), v(7);
  q << 0.1, -0.7, 0.1, -2.2, 0.1, 1.6, 0.7;
  v << 0.0, 0.2, 0.0, -0.1, 0.0, 0.0, 0.0;
  pinocchio::Data::Matrix6x J(6, model.nv);
  volatile double sink = 0.0;
  auto fk_j_crba_nle = [&] {
    pinocchio::forwardKinematics(model, data, q, v);
    pinocchio::updateFramePlacement(model, data, tcp);
    J.setZero();
    pinocchio::computeJointJacobians(model, data);
    pinocchio::getFrameJacobian(model, data, tcp, pinocchio::LOCAL_WORLD_ALIGNED, J);
    pinocchio::crba(model, data, q);
    pinocchio::nonLinearEffects(model, data, q, v);
  };
  sample("fk_jacobian_crba_nle", [&] {
    fk_j_crba_nle();
    sink = sink + J(0, 0) + data.M(0, 0) + data.nle(0);
  });
  sample("fk_jacobian_crba_nle_gravity", [&] {
    fk_j_crba_nle();
    pinocchio::computeGeneralizedGravity(model, data, q);
    sink = sink + J(0, 0) + data.M(0, 0) + data.nle(0) + data.g(0);
  });
  return 0;
}
