pairs:
  - preferred: {file: p/a.png}
    other: {file: p/b.png}
  - preferred: {file: ./p/b.png}
    other: {file: p/../p/a.png}
