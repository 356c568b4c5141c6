"""The suite's fixtures come from doremi_bt's pytest plugin (doremi_bt/pytest_plugin.py, the
``pytest11`` entry point): ``ticks``, ``symbolic_episode``, ``task_world``, ``run_skill``."""
