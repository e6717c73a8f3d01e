# SAC on Pendulum-v1, trained on the Rank2Reward reward instead of the environment's own.
# The paths are relative to the folder rl_zoo3.train runs in; docs/zoo.md has the commands that write them:
#   runs/zoo_pendulum/ranker       a ranker (sb3-r2r fit-ranker ... --out runs/zoo_pendulum/ranker)
#   runs/zoo_pendulum/demos/train  expert states, one .npy per trajectory (sb3-r2r record-demos --save-states)
# ~ and environment variables ($HOME, ${RUN}) in paths are expanded.
Pendulum-v1:
  n_timesteps: 8000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_wrapper:
    - sb3_rank2reward.zoo.Rank2RewardZooWrapper:
        ranker_dir: runs/zoo_pendulum/ranker
        method: rank2reward
        alpha: 1.0
  callback:
    - sb3_rank2reward.zoo.ZooDiscriminatorCallback:
        expert: runs/zoo_pendulum/demos/train
        train_freq: 1000
        save_dir: runs/zoo_pendulum/disc
