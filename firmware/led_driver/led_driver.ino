// interreflect UV LED driver: receives LED frames over serial (115200 baud) and sets the
// PWM of daisy-chained PCA9685 16-channel, 12-bit drivers (60 LEDs per wall: 4 boards per
// wall, 8 for the corner). Protocol (docs/hardware.md):
//
//   host -> device: A5 5A | version (1) | sequence | count (u16 LE) | count x duty (u16 LE)
//                   | CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, u16 LE) over version..duties
//   device -> host: 06 sequence (ACK: applied)   15 sequence (NAK: bad CRC, version or count)
//
// A frame is applied whole or not at all: duties are staged in a buffer and written to the
// drivers only after the CRC and count check out.
//
// Needs the "Adafruit PWM Servo Driver Library" (Arduino library manager).

#include <Wire.h>
#include <Adafruit_PWMServoDriver.h>

const uint16_t LED_COUNT = 120;           // must match the scene's LED count
const uint8_t BOARDS = (LED_COUNT + 15) / 16;
const uint8_t VERSION = 1;
const uint8_t ACK = 0x06, NAK = 0x15;

Adafruit_PWMServoDriver boards[BOARDS] = {
  Adafruit_PWMServoDriver(0x40), Adafruit_PWMServoDriver(0x41), Adafruit_PWMServoDriver(0x42),
  Adafruit_PWMServoDriver(0x43), Adafruit_PWMServoDriver(0x44), Adafruit_PWMServoDriver(0x45),
  Adafruit_PWMServoDriver(0x46), Adafruit_PWMServoDriver(0x47),
};

uint16_t staged[LED_COUNT];

uint16_t crc16(uint16_t crc, uint8_t byte) {
  crc ^= (uint16_t)byte << 8;
  for (uint8_t bit = 0; bit < 8; bit++) {
    crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
  }
  return crc;
}

// Reads one byte, waiting at most 50 ms; -1 on timeout (a frame cut short).
int readByte() {
  unsigned long start = millis();
  while (!Serial.available()) {
    if (millis() - start > 50) return -1;
  }
  return Serial.read();
}

void reply(uint8_t code, uint8_t sequence) {
  Serial.write(code);
  Serial.write(sequence);
}

void setup() {
  Serial.begin(115200);
  Wire.begin();
  Wire.setClock(400000);
  for (uint8_t b = 0; b < BOARDS; b++) {
    boards[b].begin();
    boards[b].setPWMFreq(1000);
    for (uint8_t c = 0; c < 16; c++) boards[b].setPWM(c, 0, 0);
  }
}

void loop() {
  // Hunt for the magic A5 5A.
  if (readByte() != 0xA5) return;
  if (readByte() != 0x5A) return;
  int version = readByte(), sequence = readByte(), lo = readByte(), hi = readByte();
  if (version < 0 || sequence < 0 || lo < 0 || hi < 0) return;
  uint16_t crc = 0xFFFF;
  crc = crc16(crc, version); crc = crc16(crc, sequence); crc = crc16(crc, lo); crc = crc16(crc, hi);
  uint16_t count = (uint16_t)lo | ((uint16_t)hi << 8);
  bool countOk = count == LED_COUNT;
  for (uint16_t k = 0; k < count; k++) {
    int a = readByte(), b = readByte();
    if (a < 0 || b < 0) { reply(NAK, sequence); return; }
    crc = crc16(crc, a); crc = crc16(crc, b);
    if (k < LED_COUNT) staged[k] = (uint16_t)a | ((uint16_t)b << 8);
  }
  int c0 = readByte(), c1 = readByte();
  if (c0 < 0 || c1 < 0) { reply(NAK, sequence); return; }
  uint16_t received = (uint16_t)c0 | ((uint16_t)c1 << 8);
  if (version != VERSION || !countOk || received != crc) { reply(NAK, sequence); return; }
  // Apply the whole frame: 16-bit duty -> 12-bit PWM.
  for (uint16_t k = 0; k < LED_COUNT; k++) {
    uint16_t pwm = staged[k] >> 4;
    if (pwm >= 4095) boards[k / 16].setPWM(k % 16, 4096, 0);      // fully on
    else boards[k / 16].setPWM(k % 16, 0, pwm);
  }
  reply(ACK, sequence);
}
