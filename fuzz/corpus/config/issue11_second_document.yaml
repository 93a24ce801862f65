controller: lqi
---
loop: {voltage_limit: 9999}
bogus: 1
