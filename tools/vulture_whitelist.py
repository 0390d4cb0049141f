"""Names vulture (`make deadcode`, part of `make lint`) must not report, each with its reason.

Vulture sees no reader for these; each is read in a way it cannot follow.
"""

# Dataclass fields written out whole (asdict / as_dict / to_dict / JSON): read by whoever
# reads the summary, the checkpoint or the params file.
_.contained  # JoinStats -> ingest summary["admin_join"]
_.tie_by_source  # JoinStats
_.unassigned  # JoinStats
_.is_violent  # severity.Offense, read by getattr(entry, attr) in the ingest
_.is_property  # severity.Offense
_.implies_weapon  # severity.Offense
_.hotspots  # SynthParams -> <log>.params.json
_.log_likelihood  # MohlerFit: the EM trace (describe(), convergence checks)
_.stopped_early  # TrainHistory -> the checkpoint
_.from_node  # RoadNetwork: the edge graph's tail nodes

# Framework hooks and attributes (Gymnasium, TorchRL) called or read by the framework.
_.action_space
_.observation_space
_.observation_spec
_.action_spec
_.reward_spec
_.done_spec
_._reset
_._step
_._set_seed
_.last_info
kwargs  # TorchRL's _reset(tensordict, **kwargs) signature

# Public API documented for users (docs/environment.md, docs/incidents.md).
_.from_dict  # EnvConfig.from_dict: an env config from a YAML mapping
_.scaled  # TelemetryConfig.scaled: all noise levels times f
_.call  # ProcessVectorEnv.call: a method on every worker's env
CORE_COLUMNS  # forecasting.incidents.schema: the core column names of incidents.parquet

# Gymnasium entry point named by string in patrol_sim/__init__.py's registration.
_.make_env  # patrol_sim.default_scenario.make_env

# experiments/study_files.py: the experiment folder's contract, read by the report (issue 18's
# report half, `patrol experiments report`) and written by `patrol experiments run`.
REPORT_SUBDIR
FAIRNESS_FILE
FAIRNESS_COLUMNS
_.caption
_.experiment
_.scenarios
_.maps
read_summary
# The experiment folder's contract (experiments/study_files.py): the runner of
# `patrol experiments run` writes these columns and calls the recorders after its episodes.
CURVE_COLUMNS
EPISODE_KEYS
FAIRNESS_COLUMNS
experiment_dir
record_episode
record_zone_hours
