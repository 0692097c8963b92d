"""Faces: ARKit names (arkit), capture readers (capture), the singing-face system of seed
chapter 4 (mouth, nmf, lstm, singing, evaluate), the synthetic singer data set (synthetic)
and the face-animation USD writer (usdface)."""
