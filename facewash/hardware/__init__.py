"""facewash.hardware: the RM65 controller over its TCP JSON protocol, and what runs on it.

Modules (one concept each):

- ``protocol``: framing (compact JSON + CR LF, :class:`FrameSplitter`), wire units
  (0.001 deg, 1 um, 0.001 rad, 1e-6; the ONLY place they are converted), ack fields, error
  codes, ``current_arm_state`` parsing in all three error shapes, joint-limit and movej_canfd
  (10 deg / 180 deg/s) validation, and the exception family (:class:`RM65Error`).
- ``client``: :class:`RM65Client`, a reader thread routing messages by ``command``/``state``
  into waitable queues; every wait has a timeout; movej/movel/movej_canfd, stop/pause, power,
  tool frames, completion via ``current_trajectory_state``.
- ``arm_sim`` (+ ``arm_sim_commands``, ``arm_sim_replies``, ``arm_sim_faults``):
  :class:`ArmSimServer`, a protocol-level controller simulator on 127.0.0.1 that answers the
  vendor SDK's handshake (PyPI ``robotic-arm``); ``--model 6F|B``, ``--generation 2|3``, the
  reply shapes with their sources, fault injection (:class:`Fault`, CLI ``--fault``), a
  session log of every message; ``facewash arm-sim``.
- ``arm_models``: the RM65-6F and RM65-B (d6 172.5 / 144 mm), their DH tables on the wire.
- ``arm_check``: which arm is connected (model, firmware, DH), what differs from the plan's
  kinematics, re-targeting a plan's joints to another model.
- ``protocol_rules``: the documented protocol rules checked over a session log.
- ``plan_file``: plan-directory checks before anything moves (valid flags - the whole plan's,
  or with ``--regions`` each selected region's -, SHA-256 of every file, ``plan.sha256``,
  limits, speeds, FK of the joints = pose columns); ``write_joint_plan`` for bring-up.
- ``plan_verify``: the re-verification of every sample from the plan's own files with the
  planner's checks (the one module here that imports ``facewash.planning``).
- ``execute`` (+ ``execute_config``, ``arm_session``, ``scenario``): :func:`execute_plan`
  (dry run by default), :class:`ArmSession`, ``--scenario FILE.yaml``;
  ``facewash execute PLAN --arm HOST:PORT [--regions a,b] [--move]``. Tracking is checked
  against the frames the arm could be at given their actual send times
  (:func:`~facewash.hardware.arm_session.tracking_window`); a gap in our own stream beyond
  ``ExecuteConfig.stream_stall_limit`` is a ``StreamStalled`` fault; a bad ``ExecuteConfig``
  is an ``ExecuteConfigError`` (ValueError) before connecting.
- ``acquire``: the real surround acquisition into a capture folder (written whole or not at
  all); ``facewash acquire``.
- ``session_log``: JSON-lines log of every message sent and received (never overwritten).
- ``state_poller``: background ``get_current_arm_state`` at a fixed period (RM65Driver).
- ``udp_push``: receiver of the 3rd-gen UDP ``realtime_arm_joint_state`` push
  (``ExecuteConfig.udp_push_port``; ``facewash execute --udp-push PORT``).

Try it without an arm::

    facewash arm-sim --port 8080 --speed-factor 5 &       # Ctrl-C (SIGINT) to stop
    facewash execute PLAN --arm 127.0.0.1:8080             # dry run: checks, no motion
    facewash execute PLAN --arm 127.0.0.1:8080 --move      # runs every region
    facewash arm-sim --port 8081 --fault estop=1.0 --fault delay=0.2@get_current_arm_state
    facewash arm-sim --port 8082 --fault offset=0.1@0.5    # joint 1 follows 0.1 rad off
    facewash arm-sim --port 8083 --model B                 # an RM65-B: a 6F plan is refused
    facewash execute PLAN --arm 127.0.0.1:8083 --allow-model B   # ... unless re-targeted
"""
