"""A fruit detector whose confidence shows what the view planner gains.

The paper shows YOLOv8's confidence on the target fruit rising from the initial to the final
viewpoint. No pretrained weights can be downloaded here, so the detector is trained from scratch
on the simulator's automatically labelled images (boxes from the segmentation).

Why not Ultralytics YOLOv8 by default: ``ultralytics-opencv-headless`` does install beside this
project's torch 2.14.1 / numpy 1.26.4 / opencv-python-headless (checked with ``pip install
--dry-run``), but (1) it is AGPL-3.0 and this package is BSD-3-Clause; (2) it adds 14 packages
(polars, httpx, requests, ...) to a ROS node's interpreter; (3) the smallest model, yolov8n, is
3.2 M parameters / 6.2 MB and does not learn much from scratch in the 15 minutes of one CPU
thread that training gets here. A lab's own YOLO runs behind the same interface as an optional
extra (:mod:`.yolo`, ``make yolo``). The default is a small detector of our own, in the spirit of
CenterNet (Zhou et al. 2019) with the soft "quality" targets of Generalized Focal Loss
(Li et al. 2020): a fully convolutional network that outputs, at stride 4, a heatmap of fruit
centres (sigmoid = the confidence) plus each fruit's sub-cell offset and box size.

Modules: :mod:`.boxes` (numpy: boxes from segmentation, IoU, target matching, letterbox),
:mod:`.data` (the simulator-labelled dataset), :mod:`.model` (the network, its targets and
decoding, the :class:`~.model.Detector` wrapper), :mod:`.train` (``hvp detect train``),
:mod:`.confidence` (``hvp detect confidence``: initial vs final viewpoint). Only :mod:`.boxes`
and :mod:`.data` work without torch.
"""
