"""Every node's parameters, and the ROS-free builders of what the nodes run.

A module per loop holds the parameter specs of its nodes (:class:`~fblin_ros.params.spec.Param`:
name, default, unit, range, check — the only place a default is written) and the builders that
turn a params-file section into the controller, the plant or the initial state
(``*_from_params(values)``: validation and defaults included). The ROS nodes declare these specs
and call these builders; ``sim.py`` users, the reports, ``fblin analyze``/``replay`` and the tests
call the same builders, so a node and its offline twin cannot disagree.
"""
