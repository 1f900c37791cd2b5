# The robustness study: the paper's claims (bounded error under model uncertainty, payload variations and shifting
# payloads, little dependence on noise tuning, rapid force changes) as numbers over 1000 seeded closed-loop runs.
#   agno-batch --study robustness --workers 2 --out out/robustness
# Fields: agno_msgs_free_pkg.batch.STUDY_FILE_FIELDS; each perturbation's law, unit and bound (with its reason):
# agno_msgs_free_pkg.study (StudyConfig, STUDY_BOUNDS). The model (what the estimators, controller and allocator
# assume) stays the paper's carrier; only the plant, the odometry pipeline, the measurements and the push change.
name: robustness
runs: 1000
seed: 2026
estimators: [agno, agno_tuned, ekf]
scenario: random            # a new paper70-like push table per run (scenarios.random_pushes, 1.5 x paper70's peaks)
duration: 70.0              # s, like paper70
vehicle: null               # the paper's two-quadrotor carrier
driver: agno                # the paper's observer drives the admittance
measurement_noise: true     # motion-capture noise (ERRATA), scaled per run by vary.noise
com_shift_ramp: 0.5         # s: a shifting payload slides over half a second
vary:
  mass: 0.10                # plant mass x (1 + U(-0.10, 0.10)): a payload 0.39 kg lighter or heavier
  inertia: 0.20             # each principal inertia x (1 + U(-0.20, 0.20))
  com: 0.02                 # m: static CoM offset, x and y each U(-2, 2) cm
  com_shift: 0.02           # m: mid-run (25-75 % of the run) the CoM moves by up to 2 cm per axis
  thrust: 0.05              # each quadrotor's thrust coefficient x (1 + U(-5 %, 5 %))
  motor_lag: 0.05           # s: motor time constant U(0, 50 ms)
  latency: 20.0             # ms: odometry latency U(0, 20 ms) (motion capture: 5-30 ms)
  jitter: 5.0               # ms: per-sample jitter bound U(0, 5 ms)
  noise: 2.0                # measurement sigmas x a log-uniform scale in [0.5, 2]
