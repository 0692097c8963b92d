"""Meshes and blendshape rigs: Deformation Transfer and Character Transfer (seed chapter 3).

Modules (plain functions on numpy arrays, no runner imports):
``gradient`` (triangle deformation gradients, the operator A), ``solver`` (A^T A factorised
once), ``transfer`` (Deformation Transfer), ``correspondence`` (marker-driven triangle
correspondence), ``segmentation`` (hierarchical regions), ``blending`` (polar / linear
mapping blending), ``character`` (Character Transfer), ``meshio`` (OBJ/PLY), ``demo`` (demo
assets), ``evaluation`` (Tables 3.1, 3.2), ``suggest`` (what to sculpt next), ``figures``.
Node declarations are in ``nodes``.
"""
