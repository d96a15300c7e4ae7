"""The pure building blocks every other part uses: rollouts, fixed-capacity buffers, masked
statistics, chunking and bit-exact random draws."""
