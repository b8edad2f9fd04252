"""The block detector: torchvision Faster R-CNN trained from scratch on synthetic images
(and users' own photos), with evaluation, a model card and the inference API.

Modules: ``config`` ([detector] randomisation ranges), ``synth`` and ``make_dataset``
(synthetic COCO data), ``coco`` / ``voc`` / ``data`` (datasets), ``model``, ``train``,
``evaluate``, ``card`` (weights and model card), ``detector`` (``Detector.load``/``detect``).
"""
