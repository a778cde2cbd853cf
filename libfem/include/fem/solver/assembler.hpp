#pragma once
// Energy, residual and consistent tangent of a FeModel at a displacement field.
//
// Total Lagrangian: F = I + Σ_a u_a ⊗ ∂N_a/∂X at each quadrature point; the internal force
// is f_a = Σ_q w_q P ∂N_a/∂X and the tangent K_ab = Σ_q w_q G_aᵀ (∂P/∂F) G_b, the exact
// second derivative of the discrete energy Π(u) = Σ_q w_q W(F) − λ f_extᵀu (symmetric).
//
// Tet4LockingFree: averaged nodal pressure (Bonet & Burton 1998; the nodal volume average
// of Joldes et al. 2009 / NiftySim T4ANP, written variationally). The isochoric energy is
// integrated per element with its own F; the volumetric energy is integrated at nodes:
//     Π_vol = Σ_p V_p U(J̄_p),   V_p = Σ_{e∋p} V_e/4,   J̄_p = Σ_{e∋p} (V_e/4) J_e / V_p,
// one pressure node p per (mesh node, material) pair so that the pressure may jump between
// regions. The force is Σ_e V_e p̄_e ∂J_e/∂x with p̄_e the mean of U'(J̄_p) over the element's
// nodes (Joldes' nodal pressure), and the tangent adds Σ_p V_p U''(J̄_p) g_p g_pᵀ
// (g_p = ∂J̄_p/∂x couples each node with its 2-ring) to the element terms: it is exact, so
// Newton converges quadratically and the finite-difference check holds.
// Stabilisation (FeModel::pressure_stabilisation β): the nodal average alone does not see
// an element whose J_e collapses while its patch average J̄ stays put (a zero-energy volumetric
// mode of the averaged element; measured on the phantom breast meshes: an interior tet at
// J_e 0.08 inside patches at J̄ 0.67, after which Newton stalls). A share α = min(1, β μ/K) of the
// volumetric energy is integrated per element instead:
//     Π_vol = (1 − α) Σ_p V_p U(J̄_p) + α Σ_e V_e U(J_e),
// so that mode costs an element volumetric stiffness β μ (of the order of the shear stiffness:
// no locking, which needs K ≫ μ per element), and homogeneous states — the patch test — keep
// the material's exact energy U(J). β = 0 is the unstabilised element of earlier versions.
//
// Matrix: all 3·n dofs, symmetric, upper triangle in compressed columns (CHOLMOD stype 1).
// Constrained dofs are eliminated by zeroing their rows/columns (apply_constraints).
// Assembly is OpenMP-parallel and allocation-free after construction: elements write their
// force and (node-ordered) tangent blocks into preallocated buffers in parallel, then each
// node (residual) and each matrix column node (tangent, element and nodal-pressure terms)
// gathers its contributions in a fixed order, in parallel: two barriers per evaluation and
// results that do not depend on the thread count. evaluate() reuses those buffers, so one
// Assembler must not be evaluated from two threads at once.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "fem/model/model.hpp"

namespace fem {

struct SparsePattern {
  int dofs = 0;
  std::vector<int> colptr, rowind;       // dof-level CSC, upper triangle, rows sorted
  std::vector<int> node_ptr, node_rows;  // node-level: rows a ≤ b of node column b, sorted
  int block(int a, int b) const;         // index k of node a in column b (a ≤ b), −1 if absent
  std::size_t nonzeros() const { return rowind.size(); }
};

struct Evaluation {
  bool ok = true;        // false: an element inverted (or a ln J form met J ≤ 0)
  int bad_element = -1;  // the first failing element
  double energy = 0;     // Π = internal energy − λ f_extᵀu  (Pa·mm³ = 1e-9 J)
  double min_J = 1;      // smallest det F over all quadrature points
};

class Assembler {
 public:
  explicit Assembler(const FeModel& model);

  const SparsePattern& pattern() const { return pattern_; }
  const FeModel& model() const { return model_; }
  const Eigen::VectorXd& external_force() const { return f_ext_; }  // at λ = 1, Pa·mm²

  // Π(u), R = f_int(u) − λ f_ext (size 3n, mm and Pa·mm²) and, if `tangent` is given,
  // K = ∂R/∂u in pattern order. Outputs are unspecified when !ok.
  Evaluation evaluate(const Eigen::VectorXd& u, double lambda, Eigen::VectorXd* residual,
                      std::vector<double>* tangent) const;

  // A preconditioner for the tangent with the element pattern (nodes coupled only within an
  // element): the tangent itself without nodal pressure; with it (tet4-locking-free), the plain
  // tet4 tangent whose volumetric stiffness, integrated per element, is scaled by
  // `volumetric_scale` (the element-wise volumetric stiffness bounds the nodal one from above).
  // Values in preconditioner_pattern() order. Returns !ok when an element is inverted.
  Evaluation preconditioner(const Eigen::VectorXd& u, std::vector<double>& tangent, double volumetric_scale) const;
  bool nodal_pressure() const { return anp_; }
  const SparsePattern& preconditioner_pattern() const { return anp_ ? pattern1_ : pattern_; }

  // Zeroes rows/columns of constrained dofs (keeping their diagonal, or 1 if not positive) and
  // their residual entries. `pattern`: the tangent's (default pattern()).
  void apply_constraints(std::vector<double>* tangent, Eigen::VectorXd* residual,
                         const SparsePattern* pattern = nullptr) const;
  const std::vector<char>& constrained() const { return constrained_; }

  // Profiling: evaluations without / with the tangent and their wall seconds.
  struct Counters {
    int residuals = 0, tangents = 0;
    double residual_seconds = 0, tangent_seconds = 0;
  };
  const Counters& counters() const { return counters_; }

 private:
  const FeModel& model_;
  int npe_ = 4, nq_ = 1;
  std::vector<double> grad_, weight_, shape_;  // [e][q][a][3], [e][q], [e][q][a]
  std::vector<double> body_;                   // per element body force, Pa/mm, [e][3]
  std::vector<int> pair_block_;  // [e][pair] block index for local pairs p ≤ q
  std::vector<std::pair<int, int>> local_pairs_;
  std::vector<int> node_slot_ptr_, node_slot_;  // per node: e·npe + a of its element corners
  std::vector<int> col_pair_ptr_, col_pair_;    // per node b: e·npairs + k of pairs whose larger node is b
  std::vector<int> node_pn_ptr_, node_pn_;      // per node b: pressure nodes p whose patch holds b
  mutable std::vector<double> fe_buf_, ke_buf_, elem_energy_, elem_minJ_, gp_buf_;
  mutable std::vector<char> elem_ok_;
  mutable std::vector<double> Je_, pbar_, pU_, pdU_, pd2U_;
  mutable std::vector<char> p_ok_;
  Evaluation evaluate_impl(const Eigen::VectorXd& u, double lambda, Eigen::VectorXd* residual,
                           std::vector<double>* tangent, bool element_volumetric, double volumetric_scale) const;
  SparsePattern pattern_, pattern1_;  // full; element-only (nodal pressure)
  std::vector<int> pair_block1_;      // pair_block_ in pattern1_ (nodal pressure)
  Eigen::VectorXd f_ext_;
  std::vector<char> constrained_;
  mutable Counters counters_;
  // Averaged nodal pressure data.
  bool anp_ = false;
  std::vector<int> element_pnode_;    // [e][4] pressure node of each corner
  std::vector<double> pnode_volume_;  // V_p, mm³
  std::vector<int> pnode_material_;
  std::vector<int> pnode_elem_ptr_, pnode_elems_;  // elements of each pressure node
  std::vector<int> pnode_node_ptr_, pnode_nodes_;  // sorted patch nodes of each pressure node
  std::vector<int> pnode_local_;                   // [p][elem-in-patch][4]: position in patch nodes
  std::vector<double> material_alpha_;             // element share α of the volumetric energy per material
};

}  // namespace fem
