"""The framework's defaults, each in one place: the paper's Δt and budgets."""

DETECTOR_PERIOD_S = 0.2  # [s] Δt between a step's detector queries (the paper's)
CONTROL_DT_S = 0.05  # [s] the symbolic world's control period
TIME_LIMIT_S = 20.0  # [s] an episode's limit (the paper's for every task)
MAX_REPLANS = 10  # recovery replans before an episode gives up
MAX_PLAN_STEPS = 30  # steps one plan may have before the planner is called runaway
MAX_REPEATS = 3  # the same step failing the same way, nothing changed, before an episode gives up
SETTLE_S = 1.0  # [s] the goal must hold this long after the plan ends, the robot idle, to count
