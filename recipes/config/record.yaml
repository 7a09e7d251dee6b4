# python recipes/record.py run=runs/<task>/<label>/<variant>/seed<seed> episodes=4
run: ???             # a run directory (config.yaml + checkpoints/)
episodes: 4
format: mp4          # mp4 (imageio-ffmpeg) | gif
heuristic: side      # side (actor | heuristic, same reset seeds) | separate (two files) | none
fps: 25
width: 320           # pixels per panel; null = the renderer's size
seed: 20000          # reset seed of the first episode
out: null            # default: <run>/videos

hydra:
  run:
    dir: ${run}/videos
  output_subdir: null
  job:
    chdir: false
