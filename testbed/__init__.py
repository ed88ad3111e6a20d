"""What the tests and the benchmarks share, and neither imports from the other.

- :mod:`testbed.servers`: the real app under uvicorn in a thread, free loopback ports, a
  server process's health wait and a clean environment;
- :mod:`testbed.postgres`: a throwaway PostgreSQL cluster of Debian's package;
- :mod:`testbed.synthetic`: realistic sample blocks for the store and the recorder;
- :mod:`testbed.sensor_conditions`: random legs and the sensor conditions of a real
  orthosis (AK encoder, noise, delay, stick-slip friction) for the pendulum test;
- :mod:`testbed.api_fuzz`: the schemathesis fuzz of the whole API, with its hooks
  (:mod:`testbed.fuzz_hooks`) and configuration (``schemathesis.toml``).

Not part of the installed package: the benchmarks, run as scripts, put the
repository's folder first on ``sys.path``.
"""
