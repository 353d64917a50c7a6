"""Datasets on disk (memmap TensorDicts) and their collection."""

from avid_rl.data.storage import FrameDataset, load_frames, save_frames

__all__ = ["FrameDataset", "load_frames", "save_frames"]
