# The thesis's two loading cases (chapter 2, section 2.3.2.2) on the built-in phantom:
#   baseline         - all six extrinsic plantar flexors, forces shared by PCSA (eq. 2.13)
#   toe_flexors_off  - the same with flexor hallucis longus and flexor digitorum longus at zero,
#                      "to determine the significance of toe flexor muscle forces in realistic toe
#                      load-bearing"
# Run: footfe run examples/thesis_cases.yaml -o DIR   (DIR/summary.json and the printed table hold both cases)
# Every key not given here keeps its default (footfe config --default prints them all).
loading:
  cases:
    - name: baseline
    - name: toe_flexors_off
      muscle_scale:
        flexor hallucis longus: 0.0
        flexor digitorum longus: 0.0
