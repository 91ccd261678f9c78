"""The interface contract of the BeAMS / IR-LPS localization stack.

- ``topics``: topic names (per-robot ones relative, shared ones absolute)
- ``frames``: frame ids (REP-105)
- ``qos``: QoS profiles (REP-2003 sensor pair, latched maps)
- ``layouts``: PointCloud2 record layouts (fields, datatypes, units), README table
- ``pointcloud``: pack/unpack of record batches (numpy structured arrays)
- ``conversions``: angles, stamps, planar poses <-> standard messages
- ``param_schema``: a node's parameters as one ROS-free table, shared by the node and the
  offline pipeline
- ``params``: typed, validated parameter declaration from that table; unknown-parameter refusal
- ``diagnostics``: drop counters and DiagnosticStatus building
- ``checks``: value domains of the inputs (coordinates, variances, beacon records, covariances)
- ``input_gate``: the one input gate and drop-reason scheme of every node
- ``drop_log``: counting and throttled logging of the dropped inputs
- ``wire``: messages taken and sent as serialized bytes (rosbags' type store)
- ``beacon_map``: the beacon map every consumer builds, one rule for a contested id
- ``planar``: angle wrap, SE(2) composition, the sensor-offset transform
- ``pose_history``: the one time-indexed pose store (interpolation, pruning, extrapolation policies)
- ``containment``: ``ContainedNode``, the base of every node: no callback exception ends a node
- ``scenario``: the validated scenario file of a simulated run
- ``scenario_binding``: which node parameter each scenario key decides
- ``package_files``: configuration files installed with a package
- ``progress``: progress bars of the command-line tools
- ``runner``: the common ``main()`` of every node process
- ``errors``: ``ConfigError`` (bad configuration) and ``LayoutError`` (bad message)
"""
