patch_size: 100000
pairs:
  - preferred: {file: p/a.png}
    other: {file: p/b.png}
