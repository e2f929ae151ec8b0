"""The benchmarks behind `orbit-teleop bench`: the control step (`step`), the server loop (`loop`), the dynamics
and the camera (`dynamics`), a headless run's parts (`headless`), a sweep on Ray (`sweep`); each names the machine
(`machine`) beside its figures. Speed figures live here, never in timed tests."""
