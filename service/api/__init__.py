"""The service's REST side: the FastAPI app (:mod:`~service.api.app`) and its routers.

A route about a cell is served by this instance's hub or, for a cell another instance owns, by the
:class:`~service.api.forward.RemoteHub` standing for the owner's (:mod:`service.api.forward`, the one forwarding
path); :mod:`service.api.deps` picks which. Statuses come from the error table of :mod:`schemas.errors`.
"""
