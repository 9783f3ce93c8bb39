"""The NMPC on a ship's control network: an OPC UA controller service and a plant client.

``service`` (``shipgrid serve``, :mod:`.server`) holds the controller; ``plant``
(``shipgrid plant``, :mod:`.plant`) runs the closed loop of :mod:`shipgrid.simulate` with a
:class:`~.remote.RemoteController`, which sends each measurement over OPC UA and applies the
answer, or its fail-safe to droop when none comes in time. The namespace is derived from the
model (:mod:`.namespace`) and documented in docs/opcua.md.
"""
