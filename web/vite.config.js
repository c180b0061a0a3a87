import { defineConfig } from 'vite';

// Relative asset paths: the static build works from any folder (and from a phone over HTTPS).
export default defineConfig({
  base: './',
  build: { target: 'es2022', chunkSizeWarningLimit: 4096 },
});
