"""The grasp detector: a torchvision Faster R-CNN with a yaw head (model), the dataset MCAP
reader, training, evaluation and inference for the sidecar.

    model.py     build_model(config, input): "fast" | "r50fpn", "rgb" | "rgbd" | "rgbd-relief"; YawRoIHeads
    relief.py    relief(depth): how far each pixel stands out of the surface around it
    dataset.py   load_dataset(path), export_coco, contact_sheet; DatasetError
    augment.py   flips with the yaw fix, photometric jitter (switchable)
    train.py     train(dataset_path, config, out, minutes, ...): the model file
    infer.py     Detector.load(path).detect(rgb, depth) -> [Detection]; ModelFileError
    evaluate.py  evaluate(model_path, dataset_path) -> metrics dict
    __main__.py  python -m ec_perception.detector train|eval|export|show

Submodules are imported on demand (torch takes seconds to import).
"""

import os

# OpenMP's default busy-wait made training 6x slower while a simulation shared the 2 cores
# (DESIGN §6); it must be set before torch loads libgomp, so here, before any submodule.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
