// C++ cross-check for pinocchio_bench.py: the same Pinocchio algorithms on the
// same model and states, called from C++ without any Python binding, so that
// the Python figures' overhead subtraction can be checked against a direct
// measurement.
//
// Built and run by `pinocchio_bench.py --cpp` (header-only Pinocchio from the
// `pin` wheel's cmeel prefix + Eigen 3 headers, g++ -O3 -DNDEBUG, no -march).
// Input (argv[1]): the text file pinocchio_bench.py writes from the built
// Python model (joint types, axes, placements, inertias, tip frame, states),
// so this program contains no machine data. Output: one JSON line on stdout.
//
// Timing: chunks of CHUNK calls timed with steady_clock; the figure is the
// median over all chunks of the per-call mean (robust to preemption on the
// shared cores). A checksum of the results is printed so nothing is elided.

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace pin = pinocchio;
using Vec = Eigen::VectorXd;

static const int CHUNK = 200;

static Eigen::Vector3d read3(std::istream &in) {
  Eigen::Vector3d v;
  in >> v[0] >> v[1] >> v[2];
  return v;
}

static Eigen::Matrix3d read33(std::istream &in) {
  Eigen::Matrix3d m;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) in >> m(i, j);
  return m;
}

static pin::SE3 readSE3(std::istream &in) {
  Eigen::Matrix3d r = read33(in);
  Eigen::Vector3d p = read3(in);
  return pin::SE3(r, p);
}

template <class F>
static double median_ns(int n, int rounds, F &&body) {
  std::vector<double> samples;
  for (int r = 0; r < rounds; ++r) {
    for (int s = 0; s + CHUNK <= n; s += CHUNK) {
      auto t0 = std::chrono::steady_clock::now();
      for (int k = s; k < s + CHUNK; ++k) body(k);
      auto t1 = std::chrono::steady_clock::now();
      samples.push_back(std::chrono::duration<double, std::nano>(t1 - t0).count() / CHUNK);
    }
  }
  std::nth_element(samples.begin(), samples.begin() + samples.size() / 2, samples.end());
  return samples[samples.size() / 2];
}

int main(int argc, char **argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s MODEL_AND_STATES.txt ROUNDS\n", argv[0]);
    return 2;
  }
  std::ifstream in(argv[1]);
  if (!in) {
    std::fprintf(stderr, "cannot open %s\n", argv[1]);
    return 2;
  }
  const int rounds = std::stoi(argv[2]);
  std::string tag;
  pin::Model model;
  in >> tag;  // "gravity"
  model.gravity.linear(read3(in));
  model.gravity.angular(read3(in));
  int njoints = 0;
  in >> tag >> njoints;  // "joints N" (without the universe)
  for (int i = 0; i < njoints; ++i) {
    std::string type, name;
    int parent;
    in >> tag >> name >> type >> parent;  // "joint NAME TYPE PARENT"
    pin::SE3 placement = readSE3(in);
    Eigen::Vector3d axis = read3(in);
    double mass;
    in >> mass;
    Eigen::Vector3d lever = read3(in);
    Eigen::Matrix3d inertia = read33(in);
    pin::JointIndex id;
    if (type == "JointModelRZ") {
      id = model.addJoint(parent, pin::JointModelRZ(), placement, name);
    } else if (type == "JointModelRevoluteUnaligned") {
      id = model.addJoint(parent, pin::JointModelRevoluteUnaligned(axis), placement, name);
    } else {
      std::fprintf(stderr, "unsupported joint type %s\n", type.c_str());
      return 2;
    }
    model.appendBodyToJoint(id, pin::Inertia(mass, lever, inertia), pin::SE3::Identity());
  }
  int tip_parent;
  in >> tag >> tip_parent;  // "tip PARENT"
  pin::SE3 tip_placement = readSE3(in);
  model.addFrame(pin::Frame("tip", tip_parent, tip_placement, pin::OP_FRAME));
  int n = 0;
  in >> tag >> n;  // "states N"
  if (!in || n < CHUNK) {
    std::fprintf(stderr, "bad input file (need >= %d states)\n", CHUNK);
    return 2;
  }
  const int nv = model.nv;
  std::vector<Vec> Q(n, Vec(nv)), V(n, Vec(nv)), A(n, Vec(nv));
  std::vector<std::vector<pin::Force>> FEXT(n, std::vector<pin::Force>(model.njoints, pin::Force::Zero()));
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < nv; ++j) in >> Q[k][j];
    for (int j = 0; j < nv; ++j) in >> V[k][j];
    for (int j = 0; j < nv; ++j) in >> A[k][j];
    Eigen::Vector3d f = read3(in), m = read3(in);  // already in the bucket joint frame
    FEXT[k][tip_parent] = pin::Force(f, m);
  }
  if (!in) {
    std::fprintf(stderr, "truncated input file\n");
    return 2;
  }

  pin::Data data(model);
  double sink = 0.0;
  // Warm-up.
  for (int k = 0; k < n; ++k) sink += pin::rnea(model, data, Q[k], V[k], A[k])[0];

  double t_rnea = median_ns(n, rounds, [&](int k) { sink += pin::rnea(model, data, Q[k], V[k], A[k])[1]; });
  double t_rnea_f = median_ns(n, rounds, [&](int k) {
    sink += pin::rnea(model, data, Q[k], V[k], A[k], FEXT[k])[1];
  });
  double t_der = median_ns(n, rounds, [&](int k) {
    pin::computeRNEADerivatives(model, data, Q[k], V[k], A[k]);
    sink += data.dtau_dq(1, 1);
  });
  double t_der_f = median_ns(n, rounds, [&](int k) {
    pin::computeRNEADerivatives(model, data, Q[k], V[k], A[k], FEXT[k]);
    sink += data.dtau_dq(1, 1);
  });
  double t_crba = median_ns(n, rounds, [&](int k) { sink += pin::crba(model, data, Q[k])(1, 1); });
  double t_fk = median_ns(n, rounds, [&](int k) {
    pin::forwardKinematics(model, data, Q[k]);
    pin::updateFramePlacements(model, data);
    sink += data.oMf[1].translation()[0];
  });
  // Check value: tau of state 0 with the wrench, to compare with Python.
  Vec tau0 = pin::rnea(model, data, Q[0], V[0], A[0], FEXT[0]);

  std::printf(
      "{\"tool\":\"pinocchio_bench_cpp\",\"pinocchio_version\":\"%s\",\"chunk\":%d,\"rounds\":%d,\"n\":%d,"
      "\"ops\":{\"rnea\":%.1f,\"rnea_fext\":%.1f,\"rnea_derivs\":%.1f,\"rnea_derivs_fext\":%.1f,"
      "\"crba\":%.1f,\"fk_frames\":%.1f},\"tau_wrench_state0\":[%.17g,%.17g,%.17g,%.17g],\"checksum\":%.6g}\n",
      PINOCCHIO_VERSION, CHUNK, rounds, n, t_rnea, t_rnea_f, t_der, t_der_f, t_crba, t_fk, tau0[0], tau0[1],
      tau0[2], tau0[3], sink);
  return 0;
}
