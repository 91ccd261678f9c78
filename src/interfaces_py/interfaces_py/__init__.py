"""The interface contract of the BeAMS / IR-LPS localization stack.

- ``topics``: topic names (per-robot ones relative, shared ones absolute)
- ``frames``: frame ids (REP-105)
- ``qos``: QoS profiles (REP-2003 sensor pair, latched maps)
- ``layouts``: PointCloud2 record layouts (fields, datatypes, units), README table
- ``pointcloud``: pack/unpack of record batches (numpy structured arrays)
- ``conversions``: angles, stamps, planar poses <-> standard messages
- ``params``: typed, validated parameter declaration; unknown-parameter refusal
- ``diagnostics``: drop counters and DiagnosticStatus building
- ``checks``: value domains of the inputs (coordinates, variances, beacon records, covariances)
- ``input_gate``: the one input gate and drop-reason scheme of every node
- ``planar``: angle wrap, SE(2) composition, the sensor-offset transform
- ``pose_history``: the one time-indexed pose store (interpolation, pruning, extrapolation policies)
- ``containment``: ``ContainedNode``, the base of every node: no callback exception ends a node
- ``scenario``: the validated scenario file of a simulated run
- ``runner``: the common ``main()`` of every node process
- ``errors``: ``ConfigError`` (bad configuration) and ``LayoutError`` (bad message)
"""
