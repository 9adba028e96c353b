"""Import of PeriDEM 2D and 3D scenes: YAML deck (:mod:`.yaml_input`), MSH 2.2 meshes (:mod:`.gmsh22`)
and the conversion into a perifem scene file (:mod:`.convert`, ``perifem import-peridem``)."""
from perifem.peridem.convert import Conversion, import_peridem, to_toml
from perifem.io.gmsh22 import SimplexMesh, read_msh22, regenerate
from perifem.peridem.yaml_input import IgnoredKeysWarning, PeriDEMInput, PeriDEMInputError, read_input

__all__ = ["Conversion", "import_peridem", "to_toml", "SimplexMesh", "read_msh22", "regenerate",
           "IgnoredKeysWarning", "PeriDEMInput", "PeriDEMInputError", "read_input"]
