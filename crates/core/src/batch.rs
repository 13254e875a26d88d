//! A batch of snippets as the objective takes it, and its split into shares for threads.

use burn::tensor::Tensor;

/// A batch of snippets.
#[derive(Debug, Clone)]
pub struct Batch {
    /// `[B, N, 3, H, W]`, RGB in `[0, 1]`, frames in time order.
    pub frames: Tensor<5>,
    /// `[B, 3, 3]` intrinsics at the input resolution (pixel-centre convention).
    pub intrinsics: Tensor<3>,
    /// The same snippets at a higher resolution, `[B, N, 3, H', W']` (typically `2H x 2W`):
    /// the images the loss terms compare at every scale, resized from these (2x2 average
    /// pooling down, bilinear up). With super-resolution on, the depth at `2H x 2W` is then
    /// checked against real detail instead of up-sampled input pixels (paper Sec. 3.3: a
    /// high-resolution depth learned from a low-resolution image). `None`: the input frames
    /// serve, up-sampled where a scale is finer than the input.
    pub loss_frames: Option<Tensor<5>>,
}

impl Batch {
    /// A batch whose loss images are the input frames themselves.
    pub fn new(frames: Tensor<5>, intrinsics: Tensor<3>) -> Self {
        Self {
            frames,
            intrinsics,
            loss_frames: None,
        }
    }

    /// Snippets in the batch.
    pub fn len(&self) -> usize {
        self.frames.dims()[0]
    }

    /// Whether the batch holds no snippet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Splits the batch into at most `parts` consecutive shares of whole snippets, as even as
    /// possible (the first ones one snippet larger), none empty.
    pub fn split(&self, parts: usize) -> Vec<Batch> {
        let b = self.len();
        let parts = parts.clamp(1, b.max(1));
        let (base, extra) = (b / parts, b % parts);
        let mut start = 0;
        (0..parts)
            .map(|i| {
                let n = base + usize::from(i < extra);
                let share = Batch {
                    frames: self.frames.clone().narrow(0, start, n),
                    intrinsics: self.intrinsics.clone().narrow(0, start, n),
                    loss_frames: self.loss_frames.clone().map(|f| f.narrow(0, start, n)),
                };
                start += n;
                share
            })
            .collect()
    }
}
