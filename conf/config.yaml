# avid_rl main job. Every group is swappable from the command line, e.g.
#   avid-rl task=cup_retrieval translator=identity planner=torchrl_cem oracle=noisy
# The preset (smoke | quick | paper) sets data budgets and model sizes and is applied
# last, so explicit overrides on the command line still win over it.
defaults:
  - _self_
  - task: coffee
  - translator: cyclegan
  - world_model: default
  - classifier: default
  - planner: cem
  - oracle: sim
  - algorithm: avid
  - method: avid
  - logger: csv        # csv | tensorboard | wandb | mlflow (every training loop)
  - preset: quick

seed: 0
# The planner's search sizes, set in this one place (per preset): every CEM planner
# (planner=cem | torchrl_cem) reads them; planner=random has no search to size.
search: {horizon: 10, num_candidates: 1000, num_elites: 100, iterations: 5}
# Sizes of the comparison methods (method=...), set per preset like `search`: each
# conf/method/<name>.yaml reads its own entry (method.train_steps: ${sizes.bc.train_steps}).
sizes:
  bc:
    train_steps: 1000
    batch_size: 64
    eval_trials: "${oc.select:algorithm.eval.trials,null}"
    eval_steps: null
  bco:
    inverse_steps: 1500
    policy_steps: 1500
    batch_size: 64
    online_iterations: 0
    online_episodes: 5
    eval_trials: "${oc.select:algorithm.eval.trials,null}"
    eval_steps: null
  full_video:
    inverse_steps: 1500
    policy_steps: 1500
    batch_size: 64
    online_iterations: 0
    online_episodes: 5
    eval_trials: "${oc.select:algorithm.eval.trials,null}"
    eval_steps: null
  pixel_space:
    dynamics_steps: 1500
    classifier_steps: 800
    batch_size: 32
    replan_every: 5
    horizon: 5
    num_candidates: 64
    num_elites: 8
    iterations: 3
    eval_trials: "${oc.select:algorithm.eval.trials,null}"
  tcn:
    tcn_steps: 1000
    batch_size: 32
    neg_gap: 8
    latent_dim: 32
    wm_channels: 32
    wm_steps: 1500
    wm_batch: 16
    wm_seq: 8
    # psi(z) ~ phi(decode(z)) fitted this many steps, so TCN plans at AVID's cost and sizes;
    # 0 = decode and embed every candidate step (the paper's definition, ~100x slower)
    amortize_steps: 1000
    amortize_frames: 4000
    horizon: ${search.horizon}
    num_candidates: ${search.num_candidates}
    num_elites: ${search.num_elites}
    iterations: ${search.iterations}
    online_iterations: 0
    online_episodes: 5
    eval_trials: "${oc.select:algorithm.eval.trials,null}"
    eval_steps: null
# main (the whole pipeline) | collect | warm | ingest | evaluate | fidelity | diagnose
# (avid_rl.jobs.JOBS)
job: main
run_dir: null  # null: Hydra's run folder (hydra.run.dir below)
device: cpu
# torch intra-op threads; null = the CPUs this process may use (affinity mask, cgroup quota)
# that other processes are not keeping busy at start-up, divided by the jobs a sweep runs
# side by side (avid_rl/threads.py; measured in benchmarks/bench_threads.py)
threads: null
# Artefacts of each phase are cached under here by a hash of the config they depend on,
# so a rerun (or another run sharing a phase) reuses them instead of recomputing.
cache_dir: ${oc.env:AVID_RL_CACHE,outputs/cache}

env:
  image_size: 64
  control_timestep: 0.05
  shadows: false
  max_speed: 0.6        # end-effector speed (m/s) at |action| = 1
  # end-effector workspace bounds (metres, world frame; table top at z = 0)
  workspace:
    low: [-0.38, -0.28, 0.025]
    high: [0.38, 0.32, 0.42]

# Data budgets (episodes of `steps` actions each; an episode holds steps + 1 frames).
# The preset sets these; the paper's own budgets live in the task config (task.budget).
data:
  scripted_noise: 0.1
  human_demos: {episodes: 10, steps: "${task.demo_steps}"}
  human_random: {episodes: 5, steps: 30}
  robot_random:
    episodes: 50
    steps: 30
    setting_changes: ${task.budget.setting_changes}
    settings: []  # empty: cycle through every setting of the task
    # null: the random grip command is AR(1) like the motion (a handed-over cup is dropped
    # within ~2 steps); p: a binary grip that starts where the fingers are and changes sign
    # with probability p each step, so cups get carried (docs/diagnose.md)
    grip_switch: null
  robot_demos: {episodes: 10, steps: "${task.demo_steps}"}
  # Use your own videos as the human demos: a dataset written by job=ingest.
  human_demos_path: null

# Which frame of each human demo is a stage's instruction image (the paper's user-picked
# time step t_i). Recorded demos mark the first frame a stage is done; `delay` moves each
# mark that many steps later (never past the next stage's mark), to where a person would
# say the stage is completed: "cup picked up" with the cup up, not 4 cm off the table.
# One number for every stage, or a list of one per stage 1..S (e.g. [0,3,0,0,0]).
instructions: {delay: 0}

# job=ingest: ingest.videos=<folder of mp4/gif/frame folders> ingest.stages=<yaml: name -> steps>
ingest: {videos: null, stages: null, out: null}
# job=fidelity: held-out human demos scored against their paired robot renders
fidelity: {episodes: 3}
# job=diagnose: the diagnostic ladder (docs/diagnose.md); every rung is scored by AVID's
# evaluation protocol on the same seeds, with `trials` trials
diagnose:
  rungs: [sim_planning, privileged_reward, oracle_translation, avid]
  trials: 20
  videos: 2
  from_run: null  # a finished main-job run folder: rung 4 evaluates it instead of training
  # the robot datasets whose frames where a stage holds are rung 2's positives (every frame
  # where it does not stays a negative); [robot_random] leaves out the scripted demos'
  # positives, which gather by the machine's slot (docs/diagnose.md)
  privileged_positives: [robot_random, robot_demos]
  # where each try of the privileged rungs (1-2) starts: a setting of the task (e.g.
  # coffee's gripper_around_cup, the open fingers at the cup) to ask whether the reward
  # finishes a stage from near it; AVID's rungs always start as its evaluation does
  start: default
  # rung 2 only: a pose on the way to a stage, planned to first (a privileged classifier of
  # it, then the stage's own): null, or coffee's at_cup (the open fingers around the
  # standing cup before stage 1's grasp) to ask whether a nearer goal carries the approach;
  # a list is passed in order, e.g. [above_cup,at_cup] (over the cup's rim, then down);
  # over_slot: the cup held just over the slot (0.5-6 cm up), before stage 2's release
  waypoint: null
  # how the waypoint enters the planner's reward: null = legs (each waypoint's classifier
  # until it passes alpha, then the stage's); w in (0, 1) = one reward, log(C_stage + w
  # C_waypoint), for one waypoint only
  waypoint_weight: null
  # the waypoint's C above which it counts as passed (null: algorithm.alpha)
  waypoint_alpha: null
  # the waypoint's window: the tcp's (over_slot: the held cup's) largest distance (m) from
  # the cup's (the slot's) axis; null: 0.02,
  # the lab's fingers' clearance (a wider gripper, task.sim.finger_open / finger_width,
  # forgives a wider descent)
  waypoint_radius: null
  # frames with the open fingers placed by IK near the standing cup (half inside a
  # waypoint's window) added to the waypoints' classifiers: 0 = the robot data's alone
  waypoint_frames: 0
  # rounds of Algorithm 1's refinement for the waypoints' classifiers, the simulator as the
  # oracle: each round plays waypoint_refine_trials trials on seeds of its own (80000+),
  # labels the frame at every pass by the waypoint's predicate and refits on all of them
  waypoint_refine: 0
  waypoint_refine_trials: 10
  # rung 2 only: its stage classifiers also train on the world model's imagined latents,
  # k = 1..imagined_labels steps of open-loop rollout of the recorded actions from each
  # robot frame, labelled by the simulator's labels of the frames they predict: the planner
  # scores imagined latents, not encoded ones (0: none; docs/diagnose.md)
  imagined_labels: 0
  # rung 2 only: rounds of Algorithm 1's refinement for the stage classifiers, the simulator
  # as the oracle: each round plays refine_trials trials on seeds of its own (90000+),
  # labels every frame where a C_stage passes alpha by the stage's predicate and refits
  refine: 0
  refine_trials: 10
  # rung 2 only: null, or a weight w > 0 that adds w * log C_up to every planning reward,
  # C_up a privileged classifier of "the cup has not fallen over", so a rollout that knocks
  # the cup over costs the planner something (C_stage alone scores it as a standing cup)
  guard: null

hydra:
  run:
    dir: outputs/runs/${task.name}/${preset.name}/${method.name}/seed${seed}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false
