"""The device's sessions below HTTP: one at a time, planned, recorded and run, with their limits changed live.

- :mod:`~sessions.control.service`: :class:`ControlService`, the only owner of a runner;
- :mod:`~sessions.control.launch`: a session's record, its backend's options and its runner;
- :mod:`~sessions.control.live`: the running session and the change of its limits.

Used by the server (``server/session_requests.py``) and by any script alike.
"""
