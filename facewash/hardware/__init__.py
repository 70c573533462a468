"""facewash.hardware: the RM65 controller over its TCP JSON protocol, and what runs on it.

Modules (one concept each):

- ``protocol``: framing (compact JSON + CR LF, :class:`FrameSplitter`), wire units
  (0.001 deg, 1 um, 0.001 rad, 1e-6; the ONLY place they are converted), ack fields, error
  codes, ``current_arm_state`` parsing in all three error shapes, joint-limit and movej_canfd
  (10 deg / 180 deg/s) validation, and the exception family (:class:`RM65Error`).
- ``client``: :class:`RM65Client`, a reader thread routing messages by ``command``/``state``
  into waitable queues; every wait has a timeout; movej/movel/movej_canfd, stop/pause, power,
  tool frames, completion via ``current_trajectory_state``.
- ``arm_sim``: :class:`ArmSimServer`, a protocol-level controller simulator on 127.0.0.1 with
  fault injection (:class:`Fault`, CLI ``--fault``); ``facewash arm-sim``.
- ``plan_file``: plan-directory checks before anything moves (valid flag - the whole plan's,
  or with ``--regions`` each selected region's -, SHA-256 of every file, limits, speeds, FK of
  the joints = pose columns); CSV reading/writing and hashing are ``facewash.io.plan_io``'s;
  ``write_joint_plan`` for bring-up.
- ``execute``: :func:`execute_plan` (dry run by default) and :class:`ArmSession`;
  ``facewash execute PLAN --arm HOST:PORT [--regions a,b] [--move]``. Tracking is checked
  against the frames the arm could be at given their actual send times
  (:func:`~facewash.hardware.execute.tracking_window`); a gap in our own stream beyond
  ``ExecuteConfig.stream_stall_limit`` is a ``StreamStalled`` fault; a bad ``ExecuteConfig``
  is an ``ExecuteConfigError`` (ValueError) before connecting.
- ``acquire``: the real surround acquisition into a capture folder; ``facewash acquire``.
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
"""
