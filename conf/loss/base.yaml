# Shared by cosine / nll / bayes: the paper's weights (w, c, b, a, flow, rec) = (10, 0.1, 0.1, 0.1, 1e-4, 10).
_target_: vmfcontact.objective.GraspObjective
weights:
  width: 10.0
  score: 0.1
  baseline: 0.1
  approach: 0.1
  flow: 1.0e-4
  reconstruction: 10.0
entropy_weight: 1.0e-6     # gamma of the Bayesian loss (authors' code)
match_radius: 0.02         # m: predicted contact -> nearest ground-truth contact
patch_radius: 0.02         # m: ground-truth surface patch for reconstruction
patch_points: 32
pretrain_steps: ${pretrain_steps}
