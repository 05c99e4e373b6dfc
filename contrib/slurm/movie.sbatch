#!/usr/bin/env bash
# A long movie rendered in pieces by a Slurm job array: task I renders frames
# [I * PIECE, (I + 1) * PIECE) after a warm-up of five switching times (the screen forgets
# its history within a few), each into its own directory.
#
#   sbatch --array=0-9 contrib/slurm/movie.sbatch SCENE FRAMES OUT [PIECE] [WARMUP_S] [FPS]
#
# Every piece writes OUT/piece_I/ (perceived/, projector*/ with the movie's global frame
# numbers, leds.csv, reflectance.npy, report.json); the frame files of all pieces together
# are the whole movie. Run locally with SLURM_ARRAY_TASK_ID set to try one piece.
#SBATCH --job-name=interreflect-movie
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
set -euo pipefail

scene=${1:?usage: movie.sbatch SCENE FRAMES OUT [PIECE] [WARMUP_S] [FPS]}
frames=${2:?frames (a folder, GIF or APNG)}
out=${3:?output directory}
piece=${4:-300}
warmup=${5:-300}
fps=${6:-30}
task=${SLURM_ARRAY_TASK_ID:?SLURM_ARRAY_TASK_ID is not set (run under sbatch --array, or set it)}
binary=${INTERREFLECT:-interreflect}

first=$((task * piece))
last=$((first + piece))
mkdir -p "$out"
exec "$binary" movie "$scene" --frames "$frames" --fps "$fps" \
    --frames-range "$first..$last" --warmup "$warmup" \
    --out "$out/piece_$task" ${MOVIE_ARGS:-}
