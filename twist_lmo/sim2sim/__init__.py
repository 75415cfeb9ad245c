"""sim2sim: the exported LMO controller in its own MuJoCo, driven over Redis by a closed-loop planner.

Processes (docs/protocol.md):
- ``python -m twist_lmo.sim2sim.command_server``: plays a scenario suite (or the keyboard) as a planner would and
  publishes LMO commands, primitive labels and upper-body targets;
- ``python -m twist_lmo.sim2sim.sim_server``: loads the export (twist_lmo.deploy.load_controller), simulates the
  robot at physics dt 0.001 x 20 with its own PD, applies the newest valid command and publishes the robot state;
- ``python -m twist_lmo.sim2sim.run`` (``bash sim2sim.sh``): starts Redis (or uses ``REDIS_URL``), both servers,
  and writes ``report.{md,json}``, per-tick logs and plots.
"""
