"""Process, network and load harness shared by the tests and the benchmarks (neither
imports the other): procs (spawning, watching and reaping mission processes), netlab
(network namespaces), faultlab (the fault campaign), foxglove_watch (a Foxglove protocol
client), load (the 50-robot load run and its log check), imagemap (a generated office as an
image map). Not installed with the package:
run from the repository root (pytest and the bench scripts put it on the path)."""
