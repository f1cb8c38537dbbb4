"""SUMO drives, amod's nodes control (docs/sumo.md).

- :mod:`amod_sumo.network`: the SUMO network of an exported city (plain XML,
  netconvert, every city node a junction with its id);
- :mod:`amod_sumo.replay`: the exported run (seed, requests, initial fleet);
- :mod:`amod_sumo.matching`: amod's matching rule, pure;
- :mod:`amod_sumo.sumo_fleet`: SUMO's vehicles through TraCI;
- :mod:`amod_sumo.bridge`: the run, tick by tick, over the amod bus;
- :mod:`amod_sumo.cli`: the ``amod-sumo`` command.
"""
