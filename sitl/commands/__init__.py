"""The simulator's commands (``flightsw sim``, ``flightsw mock-autopilot``, ``flightsw
world``): the one place where the product's command line reaches into ``sitl``, through
:data:`flightsw.cli.COMMANDS`."""
