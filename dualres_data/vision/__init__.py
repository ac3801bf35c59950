"""What the networks see: crops, resizes and the gaze -> network input rule.

Owns: ``image`` (pure numpy/OpenCV window, crop, resize and JPEG primitives of the paper's
geometry), ``gaze`` (:class:`~dualres.data.vision.gaze.StereoGaze`: both eyes' gaze as one value,
the only code that knows the shards' packed ``[lx, ly, rx, ry]`` layout) and ``network_input``
(blink hold, gaze outside the frame, fovea window, context and re-crop, periphery, half
resolution, channel order: the one rule export, the dataset, the evaluator and viz share).
May import: the top level of ``dualres.data`` and ``shards.columns`` (the sample's names and
sizes, a leaf module that imports nothing).
"""
