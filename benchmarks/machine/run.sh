#!/bin/bash
# What this machine gives two threads: compile and run four small OpenMP programs
# (gcc -O2 -fopenmp), each with 1 and 2 threads:
#   throughput.c  12 independent vector FMA chains, 1 chain, an integer mix: are the two
#                 CPUs separate cores (2 threads as fast as 1 on throughput-bound work)?
#   stream.c      a[i] += s b[i] over arrays of 1-160 MB: streaming bandwidth by size
#   latency.c     pointer chase and 8 independent chases in 128 MB per thread
#   rmw.c         random read-modify-write of doubles in 4-256 MB per thread
# Usage: bash benchmarks/machine/run.sh   (about a minute; nothing else should run)
set -e
cd "$(dirname "$0")"
out=$(mktemp -d)
gcc -O2 -mavx2 -mfma -fopenmp throughput.c -o "$out/throughput"
gcc -O2 -fopenmp stream.c -o "$out/stream"
gcc -O2 -fopenmp latency.c -o "$out/latency"
gcc -O2 -fopenmp rmw.c -o "$out/rmw"
export GOMP_SPINCOUNT=5000
"$out/throughput"
for mb in 4 16 32 64 160; do "$out/stream" $mb; done
"$out/latency"
for mb in 4 16 64 256; do "$out/rmw" $mb; done
rm -rf "$out"
