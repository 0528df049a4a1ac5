"""The service's Zenoh side: the endpoint (:mod:`~service.bus.zenoh_bus`), cell ownership across instances
(:mod:`~service.bus.ownership`), hub calls between instances (:mod:`~service.bus.calls`, :mod:`~service.bus.remote`)
and build orders (:mod:`~service.bus.builds`).

The keys, payload models and error codes it speaks are the tables of ``schemas``; the session configuration is
:func:`schemas.session.zenoh_config`. ``artgrid router``, the router instances are sharded behind, is a command of
:mod:`service.cli`.
"""
