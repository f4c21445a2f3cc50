"""python-can interfaces of woodctl (registered through the ``can.interface`` entry point).

* ``localcan`` (:mod:`woodctl.canbus.localcan`): a CAN bus shared by the
  processes of one user on this machine, over Unix-domain sockets.
"""
