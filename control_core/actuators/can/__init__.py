"""T-Motor AK-series motors in MIT mode over python-can: the ``can`` and ``can-emulated`` backends.

- :mod:`~control_core.actuators.can.codec`: the MIT-mode frames as pure functions;
- :mod:`~control_core.actuators.can.driver`: :class:`AkMitMotor`, the ``can`` backend;
- :mod:`~control_core.actuators.can.reply_matcher`: pairing replies with the frames sent;
- :mod:`~control_core.actuators.can.trace`: trace files written with ``can.Logger``;
- :mod:`~control_core.actuators.can.emulator`: :class:`AkMotorEmulator`, a motor's
  firmware on a python-can ``virtual`` channel;
- :mod:`~control_core.actuators.can.motor_process`: the same emulator in a process of
  its own, over the two-process bus of :mod:`~control_core.actuators.can.socket_bus`;
- :mod:`~control_core.actuators.can.emulated`: the ``can-emulated`` backend: the real
  driver talking to an emulator, in this process or in its own.

Nothing here is imported unless a CAN backend is chosen (see ``actuators.registry``).
"""
