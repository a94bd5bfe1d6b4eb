# BenchMARL task config of perimeter_defense.env.benchmarl (PerimeterDefenseTask.PERIMETER_DEFENSE).
# Every key is an option of perimeter_defense.env.torchrl_env; null keeps the package default.
defaults:
  - _self_

# N, defenders (one agent each in the "defender" group)
n_defenders: 10
# M, intruders (null: M = N)
n_intruders: null
# who learns: defenders (intruders play intruder_strategy), intruders (defenders play the
# expert), or both (two groups, "defender" and "intruder", zero-sum rewards)
agents: defenders
# scenario family: paper (intruders uniform on [-5R, 5R]^2 outside the dome) or annulus
# (uniform by area on R < r < 3R)
scenario: paper
# dome radius R in metres (null: sqrt(N / 10))
radius: null
# team reward per capture
capture_reward: 1.0
# team penalty per intrusion
intrusion_penalty: 1.0
# game steps per decision step (a decision step is cut short by any capture or intrusion)
replan_every: 10
# truncate after this many decision steps (null: only at the horizon t_max)
max_cycles: null
# time step dt in seconds (max(v_D, v_A) dt must be at most capture_radius / 2)
dt: 0.01
# horizon t_max in seconds (null: 20 R / v_A)
t_max: null
# capture radius eps in metres
capture_radius: 0.02
# v_D along the dome surface (m/s)
defender_speed: 1.0
# v_A on the ground (m/s)
intruder_speed: 1.0
# how intruders that are not agents pick their breaching point: matched (the paper's
# equilibrium, against the defender assigned to them, else the most threatening), threat, radial
intruder_strategy: matched
# N_A^f, candidate intruder slots per defender (defender actions: a slot or hold)
n_intruder_features: 10
# N_D^f, communication neighbours per defender (the graph keys and neighbour features)
n_defender_features: 3
# r_c, communication range in metres
communication_range: 1.0
# horizontal field of view of a defender in radians, facing outward
field_of_view: 3.141592653589793
# discrete intruder actions: breaching points evenly spread over the reachable arc
intruder_actions: 9
# nearest defenders in an intruder's observation
intruder_observed_defenders: 5
# add target_mask to defender observations: the slot of the intruder chased in the last step
observe_target: false
# add payoffs to defender observations: each candidate pair's payoff p* / R (paper eq. 3) and
# breaching azimuth from the defender's, solved on board
observe_payoff: false
# each defender's reward: team (every capture and intrusion) or own (its own capture, the
# team's intrusions)
reward_sharing: team
# the game of each batch that render() draws for BenchMARL's evaluation videos
render_game: 0
# longest evaluation rollout in decision steps (null: ceil(t_max / (dt replan_every)) + 1)
max_steps: null
