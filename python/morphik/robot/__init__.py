"""The robot: one serial revolute chain, from a URDF or a Pinocchio model to screw axes with exact C++ kinematics.

Floors, lowest first: `poses` (the checks of pose and configuration batches), `pinocchio` (reading a model or
a URDF into plain arrays and the map onto Pinocchio's q), `chain` (`Chain`, its canonical form, packing),
`importers` (the free functions `chain_from_urdf`, `chain_from_pinocchio`, `import_chain`), `symmetry`
(exact turns and wrist flips).
"""
