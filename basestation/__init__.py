"""fleet_basestation (folder ``basestation/``): the base station, one process per mission
(central planning, clock, liveliness, recording), its standby replica, and ``fleet mission``'s
launcher."""
