"""NanoDet, a COCO-pretrained detector on RGB, on onnxruntime (`detector`), its decode (`decode`).

Registered under the `lgr.detectors` entry points as `nanodet` (zero-shot), `nanodet-tuned` and
`nanodet-fast` (fine-tuned on renders), and `pretrained` (the best NanoDet shipped); the weights and their model card are in `weights/`.
"""
