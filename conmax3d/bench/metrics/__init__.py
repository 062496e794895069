"""Image-quality metrics of held-out renders: PSNR, SSIM and offline LPIPS."""
