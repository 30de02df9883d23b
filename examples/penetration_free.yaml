# The thesis's two cases with joints kept within 0.15 mm of bone-on-bone (issue 5's 0.2 mm check):
# two-pass joint contact, a 3000 MPa/mm bone stop augmented (Uzawa multipliers) at the GRF search's
# landed state, and the plafond's rims rounded 3 mm (at a sharp rim the first update inverted a
# talar element). Run: footfe run examples/penetration_free.yaml -o DIR
#
# Measured on the coarse phantom, 2-core machine (session 17):
#   fresh mesh, both cases: 9 min 32 s, 1.69 GB; worst bone overlap 0.139 mm (baseline, TMF 4620.9 N,
#   145 iterations) and 0.080 mm (toe flexors off, 4932.3 N, 240 iterations).
#   deterministic mesh, baseline: 4 min 03 s, 143 iterations, worst 0.134 mm.
#   Session 17: on one of three fresh meshings the toe flexors off stalled at TMF 4668 N, tissue
#   inverting in every cut-back increment: most likely the Newton lurch of a bone whose joints had
#   opened that session 18 reproduced and solver.max_correction now limits.
#   Session 18, three fresh meshings: two met the tolerance (worst 0.139 / 0.099 mm; 9 min 27 s for
#   both cases), but on the third the baseline's first augmentation update did not converge at any
#   relaxation (an MTP 2 contact point cycling at 2.4 N): the case kept its penalty state (worst
#   0.49 mm) and said the tolerance was not met. So these are not the defaults yet.
#   Session 19: that failure was the contact facets' renewal at the update's start, not the update;
#   a retried update now starts from the converged facets (there the retry converged in 6
#   iterations). The baseline alone, final code: 4 min 06 s, 1.63 GB, TMF 4621.5 N, 4 updates,
#   worst 0.14 mm. Still over the main job's 3 minutes, and one talar node under the plafond's rim
#   carries 465 N at 1.9 GPa, so not the default yet either.
#   Session 24 (the search undoes an increment that overshoots instead of unloading), the baseline
#   on a fresh mesh: TMF 4540.3 N -> 622.0 N, 121 iterations, 4 updates, worst 0.146 mm; 5 min 10 s
#   beside a standard run.
phantom:
  plafond_rim: 3.0
materials:
  joint_two_pass: true
  bone_contact_stiffness: 3000.0
  bone_penetration_tol: 0.15
loading:
  cases:
    - name: baseline
    - name: toe_flexors_off
      muscle_scale:
        flexor hallucis longus: 0.0
        flexor digitorum longus: 0.0
