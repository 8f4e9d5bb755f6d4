# The demo's closed-loop check of the offline protocol's models (make demo): both protocols,
# 10 episodes per row. The control section uses plan_eval_goal25.yaml with 30 pairs.
protocols: [fixed_goal, goal25]
notations: [abs, rel]
episodes: 10
seed: 0
