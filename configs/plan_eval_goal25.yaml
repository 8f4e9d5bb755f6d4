# The closed-loop control benchmark (lerobot-orbit-plan-eval): DINO-WM's goal25 protocol, 50
# start/goal pairs 25 steps apart from episodes the checkpoints never trained on, both notations.
#   lerobot-orbit-plan-eval --config_path=configs/plan_eval_goal25.yaml \
#       --checkpoints.teacher=... --checkpoints.lambda_16=... --dataset.root=<held-out episodes>
protocols: [goal25]
notations: [abs, rel]
episodes: 50
goal_offset: 25
goal_budget: 25
seed: 0
