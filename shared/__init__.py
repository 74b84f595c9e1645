"""The shared core: what every component of a run shares. Tasks and rewards (tasks), the
selection methods and their registry (selection), the run section and the rules every config
section is read by (runconfig), the run's Config and its one validator (config), random streams
(random_streams), message layouts (protocol), the generation record (generation), the crash
schedule (faults) and kernel compilation (jit)."""
