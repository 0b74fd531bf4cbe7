"""Synthetic scenes with known ground truth, for the tests and the benchmarks.

Every generator here makes an input whose right answer is known exactly, so a test or a benchmark can
measure a stage against it instead of against golden files. The product never imports this package
(``tests/test_layers.py`` checks that); it ships in the wheel so the tests of an installed wheel can
use it.

:mod:`lifelike.testing.faces`
    ICT-FaceKit identities placed in a photo's image space, a textured skin albedo and SH-lit renders
    (the ground truth of the coarse, lighting and expression-transfer checks).
:mod:`lifelike.testing.detail`
    Faces with known furrows, thesis Table 2.1's protocol (wrinkle recovery, chapter 2).
:mod:`lifelike.testing.hair`
    Strands on the half sphere of section 3.8 (Table 3.1), hairs drawn over a face, eyelashes on
    lids (section 3.6.5).
:mod:`lifelike.testing.video`
    Tracks and performer videos of a known face with known expression weights (chapter 4).
"""
