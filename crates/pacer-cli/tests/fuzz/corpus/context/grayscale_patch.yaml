pairs:
  - preferred: {file: p/g.png}
    other: {file: p/b.png}
