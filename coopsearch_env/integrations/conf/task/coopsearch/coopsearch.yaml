# BenchMARL task coopsearch/coopsearch: CoopSearchTask.COOPSEARCH.get_from_yaml() loads it.
# Any field of coopsearch_env.CoopSearchConfig may be set here, plus num_threads (threads of
# the Rust pool; null uses every core). The values below are the environment's defaults, the
# paper's setting. Without action_mode, BenchMARL's algorithm picks "control" (continuous) or
# "discrete"; action_mode: hybrid lets a continuous learner hand steps to the IDC planner.
n_agents: 6
n_targets: 8
max_steps: 400
sigma: 0.0
map_sharing: none
reward_mode: individual
preset: default
num_threads: null
