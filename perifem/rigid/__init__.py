"""Rigid-grain model: mass properties from the mesh, symplectic stepping, contact nodes."""
from perifem.rigid.body import GrainTemplate, RigidBody, body_from_mesh, body_from_nodes, simplex_moments
from perifem.mesh.rotations import matrix_to_quaternion, quaternion_multiply, quaternion_to_matrix
from perifem.rigid.integrator import RigidSystem

__all__ = ["GrainTemplate", "RigidBody", "RigidSystem", "body_from_mesh", "body_from_nodes", "matrix_to_quaternion",
           "quaternion_multiply", "quaternion_to_matrix", "simplex_moments"]
