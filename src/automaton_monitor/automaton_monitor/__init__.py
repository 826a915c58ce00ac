"""Task DFA from LDLf/LTLf formulas (flloat), shaped reward, counterfactual table, monitor_node.

Everything but ``monitor_node`` is plain Python + numpy (no ROS); see docs/automaton_monitor.md.
"""
