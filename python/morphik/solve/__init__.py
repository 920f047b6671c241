"""The solve path for one robot: seed sources (`seeds`), the C++ DLS stage (`polish`), selection (`select`) and
`Solver`, which wires them (`solver`). Stages are imported from their modules: `morphik.solve.seeds.UniformSeeds`.
"""
