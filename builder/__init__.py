"""shapedb offline builder: tetrahedral meshes, modal analysis and collision shapes."""
