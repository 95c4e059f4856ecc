//! The DenseBody CNN, losses, training, checkpoints, inference and fast CPU kernels
