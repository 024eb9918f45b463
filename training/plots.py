"""Figures shared by the training modules (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def confusion_matrix_png(matrix: np.ndarray, names: list[str], path: Path, title: str) -> None:
    """Row-normalised confusion matrix (rows: true class, columns: predicted), readable up to ~50 classes.

    Args:
        matrix: (n_classes, n_classes) counts.
        names: class names, in matrix order.
        path: PNG file to write.
        title: figure title.
    """
    n = len(names)
    rows = matrix.sum(axis=1, keepdims=True)
    norm = np.divide(matrix, rows, out=np.zeros_like(matrix, dtype=float), where=rows > 0)
    size = max(6.0, 0.28 * n + 2.0)
    fig, ax = plt.subplots(figsize=(size + 1.5, size))
    image = ax.imshow(norm, cmap="Blues", vmin=0.0, vmax=1.0)
    ax.set_xticks(range(n), names, rotation=90, fontsize=6 if n > 20 else 9)
    ax.set_yticks(range(n), names, fontsize=6 if n > 20 else 9)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    ax.set_title(title)
    if n <= 12:
        for i in range(n):
            for j in range(n):
                ax.text(j, i, f"{norm[i, j]:.2f}", ha="center", va="center", fontsize=8,
                        color="white" if norm[i, j] > 0.5 else "black")
    fig.colorbar(image, ax=ax, fraction=0.04, label="fraction of the true class")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def training_curves_png(history: dict[str, list[float]], path: Path, title: str, test_accuracy: float | None) -> None:
    """Loss and accuracy per epoch for the training and validation sets, with the final test accuracy."""
    epochs = np.arange(1, len(history["train_loss"]) + 1)
    fig, (ax_loss, ax_acc) = plt.subplots(1, 2, figsize=(11, 4))
    ax_loss.plot(epochs, history["train_loss"], label="train")
    ax_loss.plot(epochs, history["valid_loss"], label="validation")
    ax_loss.set_xlabel("epoch")
    ax_loss.set_ylabel("cross-entropy")
    ax_loss.legend()
    ax_acc.plot(epochs, history["train_accuracy"], label="train")
    ax_acc.plot(epochs, history["valid_accuracy"], label="validation")
    if test_accuracy is not None:
        ax_acc.axhline(test_accuracy, color="green", linestyle="--", label=f"test {test_accuracy:.3f}")
    ax_acc.set_xlabel("epoch")
    ax_acc.set_ylabel("accuracy")
    ax_acc.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
