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
match_radius: 0.01         # m: predicted contact -> nearest consistent ground-truth contact (paper: 0.02)
match_max_angle_deg: null  # a match's baseline within this angle of the contact's inward normal (null: off, paper)
score_radius: 0.005        # m: grasp-score positives are matched this close (null: every match, the paper)
patch_radius: 0.02         # m: ground-truth surface patch for reconstruction
patch_points: 32
pretrain_steps: ${pretrain_steps}
mean_loss: cosine          # nll/bayes: cosine trains the mean, the NLL/Bayesian loss the concentration | joint (paper)
width_quantile: 0.5         # the width head's quantile of the matched widths (0.5: L1, the paper); > 0.5 leans wide
