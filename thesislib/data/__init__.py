"""Offline datasets: the dataset type, ExORL I/O, reward relabelling and collection."""

from .dataset import Batch, DatasetError, OfflineDataset

__all__ = ["Batch", "DatasetError", "OfflineDataset"]
